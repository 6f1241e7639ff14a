#include "models/model_file.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "models/weight_archive.h"

namespace fs = std::filesystem;

namespace moddm::model_file {
namespace {

std::string shape_string(const torch::Tensor& t) {
  std::string s = "(";
  for (int64_t i = 0; i < t.dim(); ++i) s += (i ? ", " : "") + std::to_string(t.size(i));
  return s + ")";
}

std::string temporary_path(const std::string& path) { return path + ".tmp"; }

// Checked in slices of 1 M values: isfinite over a whole embedding table would hold temporaries of several times
// its size at once (58 MB for the sentence encoder's word pieces).
bool all_finite(const torch::Tensor& t) {
  constexpr int64_t kSlice = 1 << 20;
  const torch::Tensor flat = t.reshape(-1);
  for (int64_t at = 0; at < flat.numel(); at += kSlice)
    if (!torch::isfinite(flat.narrow(0, at, std::min(kSlice, flat.numel() - at))).all().item<bool>()) return false;
  return true;
}

// A damaged archive can describe a view that reaches past its storage (found by fuzz_model_dir); reading it
// would fail deep inside ATen.
bool fits_its_storage(const torch::Tensor& t) {
  if (!t.defined() || t.numel() == 0) return true;
  if (!t.has_storage() || t.storage_offset() < 0) return false;
  // A damaged archive can hold sizes and strides whose products overflow 64 bits: every step is checked.
  int64_t last = t.storage_offset();
  for (int64_t d = 0; d < t.dim(); ++d) {
    int64_t reach = 0;
    if (t.stride(d) < 0 || __builtin_mul_overflow(t.size(d) - 1, t.stride(d), &reach) ||
        __builtin_add_overflow(last, reach, &last))
      return false;
  }
  int64_t end_byte = 0;
  if (__builtin_add_overflow(last, int64_t(1), &last) ||
      __builtin_mul_overflow(last, int64_t(t.element_size()), &end_byte))
    return false;
  return end_byte <= int64_t(t.storage().nbytes());
}

void rename_into_place(const std::string& tmp, const std::string& path) {
  std::error_code ec;
  fs::rename(tmp, path, ec);
  if (ec) throw std::runtime_error("cannot move " + tmp + " to " + path + ": " + ec.message());
}

}  // namespace

nlohmann::json read_manifest(const std::string& dir, const std::string& file, const std::string& expected_format,
                             int supported_version, int oldest_version) {
  std::string path = (fs::path(dir) / file).string();
  std::ifstream in(path);
  if (!in)
    throw std::runtime_error("no model manifest " + path + "; pass the directory that a training run wrote");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception& e) {
    throw std::runtime_error(path + " is not valid JSON (" + e.what() + "); the file is damaged: re-export it");
  }
  if (!j.is_object() || !j.contains("format") || !j["format"].is_string())
    throw std::runtime_error(path + " has no \"format\" field; it is not a moddm model manifest");
  std::string format = j["format"];
  if (format != expected_format)
    throw std::runtime_error(path + " is a '" + format + "' file, expected '" + expected_format +
                             "'; pass the directory of the right model");
  if (!j.contains("format_version") || !j["format_version"].is_number_integer())
    throw std::runtime_error(path + " has no integer \"format_version\"");
  int version = j["format_version"];
  const int oldest = oldest_version > 0 ? oldest_version : supported_version;
  if (version < oldest)
    throw std::runtime_error(path + " has format_version " + std::to_string(version) + ", older than the " +
                             std::to_string(oldest) + " this build reads; retrain or convert the model");
  if (version > supported_version)
    throw std::runtime_error(path + " has format_version " + std::to_string(version) + ", newer than the " +
                             std::to_string(supported_version) + " this build reads; update moddm");
  return j;
}

std::string weights_path(const std::string& dir, const std::string& file, const nlohmann::json& manifest,
                         const std::string& default_name) {
  if (!manifest.contains("weights")) return (fs::path(dir) / default_name).string();
  const nlohmann::json& field = manifest["weights"];
  const std::string name = field.is_string() ? field.get<std::string>() : "";
  if (name.empty() || name == "." || name == ".." || fs::path(name).filename().string() != name)
    throw std::runtime_error((fs::path(dir) / file).string() + ": \"weights\" must be the name of a file beside it, such " +
                             "as \"" + default_name + "\", not " + field.dump().substr(0, 80) +
                             "; copy the model again or re-export it");
  return (fs::path(dir) / name).string();
}

void write_text_atomic(const std::string& path, const std::string& text) {
  std::string tmp = temporary_path(path);
  {
    std::ofstream out(tmp, std::ios::binary | std::ios::trunc);
    if (!out) throw std::runtime_error("cannot write " + tmp);
    out << text;
    out.flush();
    if (!out) throw std::runtime_error("failed writing " + tmp + " (disk full?)");
  }
  rename_into_place(tmp, path);
}

void write_manifest(const std::string& dir, const std::string& file, const nlohmann::json& manifest) {
  fs::create_directories(dir);
  write_text_atomic((fs::path(dir) / file).string(), manifest.dump(2) + "\n");
}

void save_tensors(const std::string& path, const TensorMap& tensors) {
  torch::serialize::OutputArchive archive;
  for (const auto& [name, t] : tensors) archive.write(name, t.detach().contiguous());
  std::string tmp = temporary_path(path);
  try {
    archive.save_to(tmp);
  } catch (const c10::Error& e) {
    throw std::runtime_error("cannot write weights to " + tmp + ": " + e.what_without_backtrace());
  }
  rename_into_place(tmp, path);
}

TensorMap load_tensors(const std::string& path) {
  if (!fs::exists(path))
    throw std::runtime_error("missing weight file " + path + "; copy it beside its manifest, as the training run wrote them");
  TensorMap out;
  try {
    std::string bytes = read_checked_weight_archive(path, kMaxNetworkValues * int64_t(sizeof(float)));
    torch::serialize::InputArchive archive;
    archive.load_from(bytes.data(), bytes.size());
    std::string().swap(bytes);  // the archive holds copies: the file's bytes need not stay beside the tensors
    for (const std::string& key : archive.keys()) {
      torch::Tensor t;
      archive.read(key, t);
      if (!fits_its_storage(t))
        throw std::runtime_error("tensor '" + key + "' has sizes and strides that reach past its storage");
      out[key] = t;
    }
  } catch (const c10::Error& e) {
    throw std::runtime_error("weight file " + path + " is truncated or corrupt (" +
                             std::string(e.what_without_backtrace()).substr(0, 200) +
                             "); copy the model again or re-export it");
  } catch (const std::exception& e) {
    // A damaged archive can also fail in TorchScript's type parser (torch::jit::ErrorReport, found by fuzz_model_dir).
    throw std::runtime_error("weight file " + path + " is truncated or corrupt (" + std::string(e.what()).substr(0, 200) +
                             "); copy the model again or re-export it");
  }
  return out;
}

void check_shapes(const TensorMap& loaded, const TensorMap& expected, const std::string& path) {
  for (const auto& [name, t] : expected) {
    auto it = loaded.find(name);
    if (it == loaded.end())
      throw std::runtime_error(path + " lacks tensor '" + name + "'; the weights do not belong to this model");
    if (!it->second.sizes().equals(t.sizes()))
      throw std::runtime_error(path + ": tensor '" + name + "' has shape " + shape_string(it->second) +
                               " but the manifest's config needs " + shape_string(t) +
                               "; the weights and manifest do not match: copy both files from the same run");
  }
  for (const auto& [name, t] : loaded)
    if (!expected.count(name))
      throw std::runtime_error(path + " holds unexpected tensor '" + name +
                               "'; the weights do not belong to this model");
}

TensorMap module_tensors(const torch::nn::Module& module) {
  TensorMap out;
  for (const auto& p : module.named_parameters(true)) out[p.key()] = p.value();
  for (const auto& b : module.named_buffers(true)) out[b.key()] = b.value();
  return out;
}

TensorMap read_archive_tensors(torch::serialize::InputArchive& archive, const std::string& key) {
  torch::serialize::InputArchive sub;
  archive.read(key, sub);
  TensorMap tensors;
  for (const std::string& name : sub.keys()) tensors[name] = read_archive_tensor(sub, name);
  return tensors;
}

torch::Tensor read_archive_tensor(torch::serialize::InputArchive& archive, const std::string& key) {
  torch::Tensor t;
  archive.read(key, t);
  return t;
}

TensorMap half_precision(TensorMap tensors) {
  for (auto& [name, t] : tensors) t = t.to(torch::kFloat16);
  return tensors;
}

void assign_module_tensors(torch::nn::Module& module, const TensorMap& tensors, const std::string& path) {
  TensorMap target = module_tensors(module);
  check_shapes(tensors, target, path);
  torch::NoGradGuard no_grad;
  for (auto& [name, t] : target) {
    const torch::Tensor& stored = tensors.at(name);
    // A diverged run saves NaN weights that load silently and generate NaN motion far from the cause.
    if (stored.is_floating_point() && !all_finite(stored))
      throw std::runtime_error(path + ": tensor '" + name + "' holds NaN or infinite values (a diverged training run " +
                               "or a damaged file); use an earlier checkpoint or retrain the model");
    t.copy_(stored.to(t.scalar_type()));
  }
}

int64_t config_int(const nlohmann::json& j, const std::string& key, const std::string& what) {
  if (!j.contains(key) || !j[key].is_number_integer())
    throw std::runtime_error(what + ": config field \"" + key + "\" is missing or not an integer");
  return j[key].get<int64_t>();
}

void require_at_most(int64_t value, int64_t limit, const std::string& field) {
  if (value > limit)
    throw std::invalid_argument(field + " is " + std::to_string(value) + ", more than the limit of " +
                                std::to_string(limit) + " (bounded so that a damaged manifest cannot allocate gigabytes)");
}

void require_network_size(int64_t values, const std::string& network) {
  if (values > kMaxNetworkValues)
    throw std::invalid_argument(network + " would hold " + std::to_string(values) + " parameters, more than the limit of " +
                                std::to_string(kMaxNetworkValues) +
                                " (bounded so that a damaged manifest cannot allocate gigabytes); make it narrower or "
                                "shallower");
}

nlohmann::json tensor_to_json(const torch::Tensor& t) {
  torch::Tensor c = t.detach().to(torch::kFloat64).contiguous().view(-1);
  const double* p = c.data_ptr<double>();
  return nlohmann::json(std::vector<double>(p, p + c.numel()));
}

torch::Tensor tensor_from_json(const nlohmann::json& j, int64_t expected_size, const std::string& what) {
  if (!j.is_array() || static_cast<int64_t>(j.size()) != expected_size)
    throw std::runtime_error(what + " must be an array of " + std::to_string(expected_size) + " numbers");
  std::vector<float> v;
  for (const auto& x : j) {
    if (!x.is_number()) throw std::runtime_error(what + " holds a non-number");
    // A double beyond float's range converts with undefined behaviour, so it is refused rather than cast.
    const double d = x.get<double>();
    if (!(std::abs(d) <= std::numeric_limits<float>::max()))
      throw std::runtime_error(what + " holds " + std::to_string(d) + ", outside the range of float32");
    v.push_back(static_cast<float>(d));
  }
  return torch::tensor(v, torch::kFloat32);
}

std::string shipped_model_dir(const std::string& name, const std::string& marker) {
  auto search_up = [&](fs::path dir) -> std::string {
    for (; !dir.empty(); dir = dir.parent_path()) {
      const fs::path candidate = dir / "models" / name;
      if (fs::exists(candidate / marker)) return candidate.string();
      if (dir == dir.parent_path()) break;
    }
    return {};
  };
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (!ec) {
    if (auto found = search_up(exe.parent_path()); !found.empty()) return found;
  }
  return search_up(fs::current_path());
}

}  // namespace moddm::model_file
