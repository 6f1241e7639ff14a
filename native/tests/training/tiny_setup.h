// The training tests' tiny prepared dataset with a tiny VQ-VAE beside it, and the tiny diffusion configuration
// they train on it.
#pragma once
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <vector>
#include <unistd.h>

#include "models/vqvae.h"
#include "motion/npy.h"
#include "training/train_diffusion.h"

namespace moddm {

namespace fs = std::filesystem;

// The validation losses of a training log (train_diffusion.csv), in step order.
inline std::vector<double> validation_losses(const fs::path& csv) {
  std::ifstream in(csv);
  std::string line;
  std::getline(in, line);
  std::vector<double> out;
  while (std::getline(in, line)) {
    std::vector<std::string> cols;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cols.push_back(c);
    if (cols.size() > 5 && !cols[5].empty()) out.push_back(std::stod(cols[5]));
  }
  return out;
}

// A tiny prepared dataset (HumanML3D layout) whose two captions describe two distinct motions, and a tiny
// VQ-VAE with an initialised codebook next to it.
struct TinySetup {
  fs::path root, data, model;
  TinySetup() {
    root = fs::temp_directory_path() / ("moddm_diffusion_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(root);
    data = root / "data";
    model = root / "model";
    fs::create_directories(data / "new_joint_vecs");
    fs::create_directories(data / "texts");
    std::mt19937 rng(5);
    std::normal_distribution<float> noise(0.0f, 0.05f);
    std::ofstream train(data / "train.txt"), val(data / "val.txt");
    for (int i = 0; i < 24; ++i) {
      const int kind = i % 2, frames = 48 + 4 * (i % 5);
      std::vector<float> f(size_t(frames) * kFeatureDim);
      for (int r = 0; r < frames; ++r)
        for (int d = 0; d < kFeatureDim; ++d)
          f[size_t(r) * kFeatureDim + d] = (kind ? std::sin(0.3f * r + d) : -1.0f + 0.01f * d) + noise(rng);
      const std::string id = "clip" + std::to_string(i);
      write_npy((data / "new_joint_vecs" / (id + ".npy")).string(), {frames, kFeatureDim}, f.data());
      std::ofstream((data / "texts" / (id + ".txt")).string())
          << (kind ? "a person jumps up#a/DET person/NOUN jump/VERB up/ADV#0.0#0.0\n"
                   : "a person walks slowly#a/DET person/NOUN walk/VERB slowly/ADV#0.0#0.0\n");
      (i < 20 ? train : val) << id << "\n";
    }
    std::vector<float> mean(kFeatureDim, 0.0f), std(kFeatureDim, 1.0f);
    write_npy((data / "Mean.npy").string(), {kFeatureDim}, mean.data());
    write_npy((data / "Std.npy").string(), {kFeatureDim}, std.data());
    VqConfig c;
    c.width = 16;
    c.code_dim = 8;
    c.codebook_size = 16;
    c.res_depth = 1;
    torch::manual_seed(3);
    VqVae vq(c);
    vq->quantizer()->initialise(torch::randn({64, 8}));
    save_vqvae(model.string(), vq, torch::zeros({kFeatureDim}), torch::ones({kFeatureDim}), {{"note", "test"}});
  }
  ~TinySetup() { fs::remove_all(root); }

  // A model directory holding only this setup's VQ-VAE, for a second training run.
  fs::path tokenizer_copy(const std::string& name) const {
    const fs::path dir = root / name;
    fs::create_directories(dir);
    for (const char* f : {"vqvae.json", "vqvae.pt"}) fs::copy_file(model / f, dir / f);
    return dir;
  }

  TrainDiffusionOptions options(int64_t iterations) const { return options_for(data, model, iterations); }

  static TrainDiffusionOptions options_for(const fs::path& data, const fs::path& model, int64_t iterations) {
    TrainDiffusionOptions o;
    o.data_dir = data.string();
    o.model_dir = model.string();
    o.iterations = iterations;
    o.batch = 16;
    o.lr = 2e-3;
    o.warmup = 5;
    o.val_every = 20;
    o.checkpoint_every = 20;
    o.log_every = 10;
    o.val_samples = 64;
    o.config.denoiser.width = 32;
    o.config.denoiser.layers = 1;
    o.config.denoiser.heads = 2;
    o.config.denoiser.steps = 20;
    o.config.text.width = 32;
    o.config.text.layers = 1;
    o.config.text.heads = 2;
    o.config.denoiser.dropout = o.config.text.dropout = 0.0;
    return o;
  }
};

}  // namespace moddm
