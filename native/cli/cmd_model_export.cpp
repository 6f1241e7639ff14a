#include <cstdio>
#include <filesystem>

#include "cli/command.h"
#include "models/motion_generator.h"
#include "models/vqvae.h"
#include "text/coverage.h"
#include "dataset/motion_dataset.h"

namespace fs = std::filesystem;

namespace {

// Training-caption counts of every word from DATA_DIR's train split (texts/<id>.txt of the ids in train.txt),
// for a model trained before `train diffusion` stored them.
moddm::CaptionWordCounts counts_from_data(const std::string& data_dir) {
  std::vector<std::string> captions;
  for (const std::string& id : moddm::read_split_ids(data_dir, "train"))
    for (const moddm::Caption& caption : moddm::read_captions((fs::path(data_dir) / "texts" / (id + ".txt")).string()))
      captions.push_back(caption.text);
  moddm::CaptionWordCounts counts = moddm::count_caption_words(captions);
  counts.source = "moddm model export --word-counts-from " + data_dir + " (train split)";
  return counts;
}

// Copies the two stages of a trained model directory without its checkpoints and token caches, optionally
// with float16 weights: what `models/default` ships.
int export_model(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {"half"});
  args.allow_only({"model", "out", "half", "guidance", "truncation", "word-counts-from", "blend-with", "blend"});
  const std::string src = args.require("model"), dst = args.require("out");
  if (fs::exists(dst) && fs::weakly_canonical(src) == fs::weakly_canonical(dst))
    throw std::invalid_argument("--out must differ from --model");
  const bool half = args.has("half");
  auto tokenizer = moddm::MotionTokenizer::load(src);
  moddm::Vocabulary vocabulary;
  nlohmann::json manifest;
  auto diffusion = moddm::load_diffusion(src, vocabulary, manifest);
  // Validated before anything is written, so that a bad value leaves no half-exported directory.
  diffusion->set_sampling_defaults(args.get_double("guidance", diffusion->config().default_guidance),
                                   args.get_double("truncation", diffusion->config().default_truncation));
  nlohmann::json training = manifest.value("training", nlohmann::json::object());
  if (args.has("blend-with") != args.has("blend"))
    throw std::invalid_argument("--blend-with DIR and --blend W go together: W of DIR's weights, 1 - W of --model's");
  if (args.has("blend-with")) {
    const std::string with = args.get("blend-with", "");
    const double weight = args.get_double("blend", 0.0);
    moddm::Vocabulary other_vocabulary;
    nlohmann::json other_manifest;
    auto other = moddm::load_diffusion(with, other_vocabulary, other_manifest);
    moddm::blend_weights(diffusion, vocabulary, other, other_vocabulary, weight);
    training["blend"] = {{"with", with}, {"weight", weight},
                         {"with_training", other_manifest.value("training", nlohmann::json::object())}};
  }
  if (args.has("word-counts-from")) {
    moddm::CaptionWordCounts counts = counts_from_data(args.get("word-counts-from", ""));
    // Only the vocabulary's words: those the model can read.
    std::map<std::string, int64_t> known;
    for (const auto& [word, n] : counts.words)
      if (vocabulary.contains(word)) known[word] = n;
    counts.words = known;
    const int64_t trained = training.value("train_captions", int64_t(0));
    if (trained > 0 && trained != counts.captions)
      std::fprintf(stderr, "warning: %lld training captions counted, the model's summary says it trained on %lld: "
                   "is this the data it was trained on?\n", (long long)counts.captions, (long long)trained);
    training["word_counts"] = counts.to_json();
  }
  moddm::save_vqvae(dst, tokenizer.model(), tokenizer.mean(), tokenizer.std(),
                    tokenizer.manifest().value("training", nlohmann::json::object()), half);
  moddm::save_diffusion(dst, diffusion, vocabulary, training, half);
  if (moddm::Repertoire::exists(src)) moddm::Repertoire::load(src).save(dst);
  // Loading the copy checks that both stages fit together.
  moddm::MotionGenerator::load(dst);
  uintmax_t bytes = 0;
  for (const auto& entry : fs::directory_iterator(dst))
    if (entry.is_regular_file()) bytes += entry.file_size();
  std::printf("wrote %s (%s weights, %.1f MB; default guidance %g, truncation %g)\n", dst.c_str(),
              half ? "float16" : "float32", bytes / 1e6, diffusion->config().default_guidance,
              diffusion->config().default_truncation);
  return 0;
}

const moddm::cli::RegisterCommand reg("model export",
                                      "copy a trained model (both stages) without training files: --model SRC "
                                      "--out DST [--half] [--guidance s] [--truncation r] (the model's sampling defaults) "
                                      "[--word-counts-from DATA] (store each word's training-caption count from "
                                      "DATA's train split, for the coverage report) [--blend-with DIR --blend W] "
                                      "(the diffusion's weights interpolated, W of DIR's: a fine-tune blended with "
                                      "the model it began from)",
                                      export_model);

}  // namespace
