// How well a motion tokenizer (VQ-VAE) reconstructs a split: what `train vq` validates with, `tokens evaluate`
// reports, and the tokenizer's part of the metric suite.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <vector>
#include <nlohmann/json.hpp>

#include "dataset/motion_dataset.h"
#include "models/vqvae.h"

namespace moddm {

// One clip's reconstruction error, for finding which motions a tokenizer cannot represent.
struct ClipReconstruction {
  std::string id;
  std::string source;
  int64_t frames = 0;
  double mpjpe_mm = 0, root_aligned_mpjpe_mm = 0;
  nlohmann::json to_json() const;
};

struct VqValidation {
  double reconstruction = 0;  // SmoothL1 on normalised features
  double mpjpe_mm = 0;        // decoded vs real global joint positions (features_to_joints)
  // Each frame's joints relative to its own pelvis, as MoMask/T2M-GPT report tokenizer MPJPE: the root
  // trajectory's drift is left out.
  double root_aligned_mpjpe_mm = 0;
  double usage = 0;           // fraction of codes used on the validation set
  double perplexity = 0;
  int64_t clips = 0, frames = 0;
  std::vector<ClipReconstruction> per_clip;  // in the split's order
  // Root-aligned MPJPE of each clip source (frame-weighted), so that a merged set's figure does not hide a small
  // source behind a large one.
  std::map<std::string, double> root_aligned_mpjpe_mm_by_source() const;
  nlohmann::json to_json() const;
};

// Whole clips cropped to multiples of 4 frames, encoded with `search`; max_clips 0 means all.
VqValidation validate_vq(VqVae& model, const MotionDataset& val, int64_t max_clips = 0,
                         const TokenSearch& search = {});

}  // namespace moddm
