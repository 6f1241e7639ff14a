// `moddm model repertoire`: (re)builds what a model that reads sentences knows from the prepared set it was
// trained on, for telling the prompts it can follow from the others.
#include <cstdio>
#include <filesystem>

#include "cli/command.h"
#include "dataset/dataset_files.h"
#include "models/motion_generator.h"
#include "motion/npy.h"
#include "training/train_diffusion.h"

namespace fs = std::filesystem;

namespace {

// The split's clips with their captions (texts/<id>.txt); their motion is read only for its length.
std::vector<moddm::TokenClip> caption_clips(const std::string& data_dir, const std::string& split) {
  std::vector<moddm::TokenClip> clips;
  for (const std::string& id : moddm::read_split_ids(data_dir, split))
    clips.push_back({id, {}, moddm::read_captions((fs::path(data_dir) / "texts" / (id + ".txt")).string())});
  return clips;
}

int build_repertoire(const std::vector<std::string>& argv) {
  moddm::cli::Args args(argv, {});
  args.allow_only({"model", "data", "min-similarity", "min-support"});
  const std::string model_dir = args.require("model"), data_dir = args.require("data");
  const double min_similarity = args.get_double("min-similarity", moddm::Repertoire::kDefaultMinSimilarity);
  const int64_t min_support = args.get_int("min-support", int(moddm::Repertoire::kDefaultMinSupport));
  if (!(min_similarity > -1.0 && min_similarity < 1.0) || min_support < 1)
    throw std::invalid_argument("--min-similarity must be in (-1, 1) and --min-support at least 1");
  moddm::Vocabulary vocabulary;
  nlohmann::json manifest;
  const moddm::MotionDiffusion diffusion = moddm::load_diffusion(model_dir, vocabulary, manifest);
  if (!diffusion->config().sentence)
    throw std::invalid_argument(model_dir + " reads its own vocabulary; its coverage report needs no repertoire");
  const std::string encoder_dir = moddm::find_text_encoder(model_dir);
  const auto encoder = moddm::SentenceEncoder::load(encoder_dir);
  diffusion->config().sentence->check_encoder(*encoder, model_dir);
  const auto train = caption_clips(data_dir, "train");
  const auto val = caption_clips(data_dir, "val");
  std::vector<std::string> texts;
  for (const auto* clips : {&train, &val})
    for (const moddm::TokenClip& clip : *clips)
      for (const moddm::Caption& caption : clip.captions) texts.push_back(caption.text);
  moddm::ProgressBar bar("encode captions", int64_t(texts.size()));
  const moddm::CaptionFeatureTable table =
      moddm::CaptionFeatureTable::encode(*encoder, texts, diffusion->config().sentence->max_tokens, bar.callback());
  bar.finish();
  // Whole tokens, as training measures its clips.
  const int64_t fpt = diffusion->config().frames_per_token;
  std::vector<double> train_seconds;
  for (const moddm::TokenClip& clip : train) {
    const std::string motion = (fs::path(data_dir) / "new_joint_vecs" / (clip.id + ".npy")).string();
    train_seconds.push_back(double(moddm::read_npy(motion).dim(0) / fpt * fpt) / double(diffusion->config().fps));
  }
  const moddm::Repertoire repertoire = moddm::build_repertoire(
      train, train_seconds, val, table, [](const std::string& line) { std::fprintf(stderr, "%s\n", line.c_str()); }, min_similarity,
      min_support);
  repertoire.save(model_dir);
  std::printf("wrote %s/%s (%zu captions)\n", model_dir.c_str(), moddm::Repertoire::kManifest, repertoire.size());
  return 0;
}

const moddm::cli::RegisterCommand reg("model repertoire",
                                      "store what a model that reads sentences was trained on: --model DIR --data DATA "
                                      "(the prepared set it was trained on) [--min-similarity 0.55] [--min-support 5] "
                                      "(a prompt is outside when fewer recordings than that have a caption that near)",
                                      build_repertoire);

}  // namespace
