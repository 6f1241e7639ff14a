// Model directories: `<name>.json` (a self-describing manifest with format name, format_version, config,
// normalisation and training summary) next to `<name>.pt` (named tensors). Shared by every model kind.
#pragma once
#include <torch/torch.h>

#include <map>
#include <nlohmann/json.hpp>
#include <string>

namespace moddm::model_file {

using TensorMap = std::map<std::string, torch::Tensor>;

// Reads dir/<file> and checks `format` == expected_format and oldest_version <= `format_version` <=
// supported_version (oldest_version 0: supported_version only); throws std::runtime_error saying what was found,
// what was expected, and what to do.
nlohmann::json read_manifest(const std::string& dir, const std::string& file, const std::string& expected_format,
                             int supported_version, int oldest_version = 0);
// Writes `manifest` to dir/<file> atomically (temporary file + rename), creating dir if needed.
void write_manifest(const std::string& dir, const std::string& file, const nlohmann::json& manifest);
void write_text_atomic(const std::string& path, const std::string& text);

// dir/<the manifest's "weights">, or dir/default_name when it names none. The weights lie beside their manifest: a
// "weights" that is not a plain file name is refused (std::runtime_error naming dir/<file>).
std::string weights_path(const std::string& dir, const std::string& file, const nlohmann::json& manifest,
                         const std::string& default_name);

// Named tensors in a torch::serialize archive, written atomically.
void save_tensors(const std::string& path, const TensorMap& tensors);
TensorMap load_tensors(const std::string& path);
// Checks that `loaded` has exactly the names and shapes of `expected`; throws listing the first mismatch.
void check_shapes(const TensorMap& loaded, const TensorMap& expected, const std::string& path);

// A module's parameters and buffers by their dotted names.
TensorMap module_tensors(const torch::nn::Module& module);
// Checkpoint reading: the tensors of the sub-archive `key` by name, and one tensor read into a fresh tensor
// (InputArchive::read into a tensor it filled before tries to resize it in place, which fails).
TensorMap read_archive_tensors(torch::serialize::InputArchive& archive, const std::string& key);
torch::Tensor read_archive_tensor(torch::serialize::InputArchive& archive, const std::string& key);
// The same tensors stored as float16 (shipped models; loading converts back to the module's dtype).
TensorMap half_precision(TensorMap tensors);
// Copies `tensors` into `module` (converting dtype, e.g. fp16 storage -> fp32) after check_shapes.
void assign_module_tensors(torch::nn::Module& module, const TensorMap& tensors, const std::string& path);

// <dir>/models/<name> for the nearest dir above the executable, then above the working directory, that holds
// models/<name>/<marker>: the shipped model directories of a source tree or build. Empty when there is none.
std::string shipped_model_dir(const std::string& name, const std::string& marker);

// The integer j[key]; throws std::runtime_error "<what>: config field "<key>" is missing or not an integer".
int64_t config_int(const nlohmann::json& j, const std::string& key, const std::string& what);

// Throws std::invalid_argument naming `field` and the limit when value > limit. The config fields that size tensors
// are bounded, so that a damaged or forged manifest is refused before it allocates gigabytes or hangs.
void require_at_most(int64_t value, int64_t limit, const std::string& field);
// Each field may be in range while their product is not (a VQ-VAE of width 4096 with four levels of eight residual
// blocks holds 4.8 G values, 19 GB): the whole network is bounded too. 100 M values (400 MB in fp32) is about ten
// times the shipped networks together.
inline constexpr int64_t kMaxNetworkValues = 100'000'000;
// Throws std::invalid_argument naming `network`, its size and the limit when values > kMaxNetworkValues.
void require_network_size(int64_t values, const std::string& network);

// (n,) float tensor <-> JSON array (Mean/Std in manifests).
nlohmann::json tensor_to_json(const torch::Tensor& t);
torch::Tensor tensor_from_json(const nlohmann::json& j, int64_t expected_size, const std::string& what);

}  // namespace moddm::model_file
