#include "eval/tokenizer_validation.h"

#include <algorithm>
#include <stdexcept>

#include "motion/feature_codec.h"

namespace moddm {

nlohmann::json VqValidation::to_json() const {
  return {{"reconstruction", reconstruction}, {"mpjpe_mm", mpjpe_mm}, {"root_aligned_mpjpe_mm", root_aligned_mpjpe_mm},
          {"codebook_usage", usage},
          {"perplexity", perplexity}, {"clips", clips}, {"frames", frames}};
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
    for (Eigen::Index r = 0; r < a.rows(); ++r) {
      const Eigen::RowVector3d root_error = a.row(r).segment<3>(0) - b.row(r).segment<3>(0);
      for (int j = 0; j < kNumJoints; ++j) {
        const Eigen::RowVector3d error = a.row(r).segment<3>(3 * j) - b.row(r).segment<3>(3 * j);
        joint_error_sum += error.norm();
        aligned_error_sum += (error - root_error).norm();
        ++joint_count;
      }
    }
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
