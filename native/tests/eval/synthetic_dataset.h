// A small dataset in HumanML3D layout whose motions depend on their action and style labels, for evaluator
// and evaluation tests. Written to a fresh temporary directory.
#pragma once
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>
#include <unistd.h>
#include <vector>

#include "motion/npy.h"
#include "motion/skeleton.h"

namespace moddm::testing {

inline std::string write_synthetic_dataset(const std::string& name, int clips_per_label = 8, uint64_t seed = 1) {
  namespace fs = std::filesystem;
  fs::path dir = fs::temp_directory_path() / ("moddm-eval-" + name + "-" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir / "new_joint_vecs");
  fs::create_directories(dir / "texts");
  const std::vector<std::string> actions = {"walk", "jump", "wave"}, styles = {"happy", "tired"};
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.05);
  std::uniform_int_distribution<int> length(40, 90);
  std::vector<double> sum(kFeatureDim, 0), sq(kFeatureDim, 0);
  double rows_total = 0;
  std::ofstream labels(dir / "labels.tsv"), train(dir / "train.txt"), val(dir / "val.txt"), test(dir / "test.txt");
  labels << "id\tsource\tcontent\tstyle\tfirst_frame\tlast_frame\n";
  int n = 0;
  for (size_t a = 0; a < actions.size(); ++a)
    for (size_t s = 0; s < styles.size(); ++s)
      for (int c = 0; c < clips_per_label; ++c, ++n) {
        char id[16];
        std::snprintf(id, sizeof id, "%06d", n);
        int rows = length(rng);
        std::vector<float> f(static_cast<size_t>(rows) * kFeatureDim);
        for (int t = 0; t < rows; ++t)
          for (int d = 0; d < kFeatureDim; ++d) {
            // Action: a frequency on the first half of the dims; style: an offset on the second half.
            double v = d < kFeatureDim / 2 ? std::sin(0.1 * (a + 1) * t + d) : (s == 0 ? 0.5 : -0.5) + 0.01 * d;
            v += noise(rng);
            f[static_cast<size_t>(t) * kFeatureDim + d] = static_cast<float>(v);
            sum[d] += v;
            sq[d] += v * v;
          }
        rows_total += rows;
        write_npy((dir / "new_joint_vecs" / (std::string(id) + ".npy")).string(), {rows, kFeatureDim}, f.data());
        std::ofstream txt(dir / "texts" / (std::string(id) + ".txt"));
        txt << "a person does a " << styles[s] << " " << actions[a] << "#a/DET person/NOUN#0.0#0.0\n";
        txt << "someone " << actions[a] << "s in a " << styles[s] << " way#someone/PRON#0.0#0.0\n";
        labels << id << "\tsynthetic\t" << actions[a] << "\t" << styles[s] << "\t0\t" << rows << "\n";
        (c % 4 == 0 ? test : c % 4 == 1 ? val : train) << id << "\n";
      }
  std::vector<float> mean(kFeatureDim), std(kFeatureDim);
  for (int d = 0; d < kFeatureDim; ++d) {
    mean[d] = static_cast<float>(sum[d] / rows_total);
    std[d] = static_cast<float>(std::sqrt(std::max(1e-6, sq[d] / rows_total - mean[d] * mean[d])));
  }
  write_npy((dir / "Mean.npy").string(), {kFeatureDim}, mean.data());
  write_npy((dir / "Std.npy").string(), {kFeatureDim}, std.data());
  return dir.string();
}

}  // namespace moddm::testing
