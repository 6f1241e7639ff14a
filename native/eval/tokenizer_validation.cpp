#include "eval/tokenizer_validation.h"

#include <algorithm>
#include <stdexcept>

#include "motion/feature_codec.h"

namespace moddm {

std::map<std::string, double> VqValidation::root_aligned_mpjpe_mm_by_source() const {
  std::map<std::string, std::pair<double, int64_t>> sums;
  for (const auto& c : per_clip) {
    auto& [error, frames] = sums[c.source];
    error += c.root_aligned_mpjpe_mm * c.frames;
    frames += c.frames;
  }
  std::map<std::string, double> out;
  for (const auto& [source, sum] : sums) out[source] = sum.first / std::max<int64_t>(sum.second, 1);
  return out;
}

nlohmann::json VqValidation::to_json() const {
  return {{"reconstruction", reconstruction},
          {"mpjpe_mm", mpjpe_mm},
          {"root_aligned_mpjpe_mm", root_aligned_mpjpe_mm},
          {"root_aligned_mpjpe_mm_by_source", root_aligned_mpjpe_mm_by_source()},
          {"codebook_usage", usage},
          {"perplexity", perplexity},
          {"clips", clips},
          {"frames", frames}};
}

nlohmann::json ClipReconstruction::to_json() const {
  return {{"id", id}, {"source", source}, {"frames", frames}, {"mpjpe_mm", mpjpe_mm},
          {"root_aligned_mpjpe_mm", root_aligned_mpjpe_mm}};
}

VqValidation validate_vq(VqVae& model, const MotionDataset& val, int64_t max_clips, const TokenSearch& search) {
  torch::NoGradGuard no_grad;
  const bool was_training = model->is_training();
  model->eval();
  const int64_t f = model->config().frames_per_token();
  const int64_t k = model->config().codebook_size;
  torch::Tensor counts = torch::zeros({k}, torch::kLong);
  double recon_sum = 0, joint_error_sum = 0, aligned_error_sum = 0;
  int64_t joint_count = 0;
  VqValidation out;
  size_t n = max_clips > 0 ? std::min<size_t>(val.size(), max_clips) : val.size();
  for (size_t i = 0; i < n; ++i) {
    int64_t rows = val.clip(i).length / f * f;
    if (rows == 0) continue;
    torch::Tensor raw = val.clip_tensor(i).narrow(0, 0, rows);
    torch::Tensor x = val.normalise(raw).unsqueeze(0);
    torch::Tensor tokens = model->encode(x, val.mean(), val.std(), search);
    torch::Tensor recon = model->decode(tokens);
    recon_sum += torch::smooth_l1_loss(recon, x).item<double>() * rows;
    counts += torch::bincount(tokens.view(-1), {}, k);

    torch::Tensor decoded = (recon.squeeze(0) * val.std() + val.mean()).to(torch::kFloat64).contiguous();
    Features decoded_features = Eigen::Map<const Features>(decoded.data_ptr<double>(), rows, kFeatureDim);
    torch::Tensor real = raw.to(torch::kFloat64).contiguous();
    Features real_features = Eigen::Map<const Features>(real.data_ptr<double>(), rows, kFeatureDim);
    Joints a = features_to_joints(decoded_features), b = features_to_joints(real_features);
    double clip_error = 0, clip_aligned_error = 0;
    for (Eigen::Index r = 0; r < a.rows(); ++r) {
      const Eigen::RowVector3d root_error = a.row(r).segment<3>(0) - b.row(r).segment<3>(0);
      for (int j = 0; j < kNumJoints; ++j) {
        const Eigen::RowVector3d error = a.row(r).segment<3>(3 * j) - b.row(r).segment<3>(3 * j);
        clip_error += error.norm();
        clip_aligned_error += (error - root_error).norm();
      }
    }
    joint_error_sum += clip_error;
    aligned_error_sum += clip_aligned_error;
    joint_count += a.rows() * kNumJoints;
    const double per_joint_mm = 1000.0 / double(a.rows() * kNumJoints);
    out.per_clip.push_back(
        {val.clip(i).id, val.clip(i).source, rows, clip_error * per_joint_mm, clip_aligned_error * per_joint_mm});
    ++out.clips;
    out.frames += rows;
  }
  if (out.frames == 0) throw std::runtime_error("no validation clip has at least " + std::to_string(f) + " frames");
  out.reconstruction = recon_sum / out.frames;
  out.mpjpe_mm = 1000.0 * joint_error_sum / std::max<int64_t>(joint_count, 1);
  out.root_aligned_mpjpe_mm = 1000.0 * aligned_error_sum / std::max<int64_t>(joint_count, 1);
  out.usage = (counts > 0).sum().item<double>() / k;
  torch::Tensor p = counts.to(torch::kFloat64) / counts.sum().item<double>();
  out.perplexity = torch::exp(-(p * torch::log(p + 1e-12)).sum()).item<double>();
  if (was_training) model->train();
  return out;
}

}  // namespace moddm
