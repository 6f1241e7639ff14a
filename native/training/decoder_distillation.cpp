#include "training/decoder_distillation.h"

#include <stdexcept>

#include "models/model_file.h"
#include "motion/token_file.h"

namespace moddm {

void DecoderDistillationOptions::validate() const {
  if (!enabled()) return;
  if (!(weight > 0)) throw std::invalid_argument("--distill-weight must be positive");
  if (!(replace >= 0 && replace < 1)) throw std::invalid_argument("--distill-replace must be in [0, 1)");
  if (!(max_teacher_error_mm > 0)) throw std::invalid_argument("--distill-max-error must be a positive error in mm");
}

nlohmann::json DecoderDistillationOptions::to_json() const {
  return {{"teacher", teacher},
          {"weight", weight},
          {"replace", replace},
          {"max_teacher_error_mm", max_teacher_error_mm},
          {"generated", generated}};
}

DecoderDistillation::DecoderDistillation(const DecoderDistillationOptions& options, VqVaeImpl& student,
                                         const torch::Tensor& mean, const torch::Tensor& std)
    : options_(options), teacher_(MotionTokenizer::load(options.teacher)), mean_(mean), std_(std) {
  options_.validate();
  if (!student.encoder_frozen())
    throw std::invalid_argument("--distill-from needs --freeze-encoder: the two decoders must read the same codes");
  const auto differs = [](const torch::Tensor& a, const torch::Tensor& b) {
    return !a.sizes().equals(b.sizes()) || !torch::equal(a.to(torch::kFloat), b.to(torch::kFloat));
  };
  const model_file::TensorMap mine = model_file::module_tensors(student);
  const model_file::TensorMap theirs = model_file::module_tensors(*teacher_.model());
  for (const auto& [name, tensor] : mine) {
    if (name.rfind("encoder.", 0) != 0 && name != "quantizer.codebook") continue;
    const auto found = theirs.find(name);
    if (found == theirs.end() || differs(tensor, found->second))
      throw std::invalid_argument(options.teacher + " is not the tokenizer this run starts from: its " + name +
                                  " differs, so its decoder reads other codes (distil from the --init-from model)");
  }
  if (differs(teacher_.mean(), mean) || differs(teacher_.std(), std))
    throw std::invalid_argument(options.teacher + "'s normalisation (Mean/Std) is not the one this run trains with");
  teacher_.model()->eval();
  if (options_.generated.empty()) return;
  const int64_t codes = teacher_.codebook_size();
  for (std::vector<int64_t>& sequence : read_token_sequences(options_.generated)) {
    for (int64_t token : sequence)
      if (token < 0 || token >= codes)
        throw std::invalid_argument(options_.generated + ": token " + std::to_string(token) + " is not one of the " +
                                    std::to_string(codes) + " codes of " + options_.teacher +
                                    " (sample the sequences with a model on this tokenizer)");
    generated_.push_back(torch::tensor(sequence, torch::kLong));
  }
}

torch::Tensor DecoderDistillation::generated_windows(int64_t count, int64_t length) const {
  std::vector<const torch::Tensor*> long_enough;
  for (const torch::Tensor& sequence : generated_)
    if (sequence.size(0) >= length) long_enough.push_back(&sequence);
  if (long_enough.empty())
    throw std::invalid_argument(options_.generated + " has no sequence of the " + std::to_string(length) +
                                " tokens a training window holds; sample longer ones");
  std::vector<torch::Tensor> windows;
  for (int64_t i = 0; i < count; ++i) {
    const torch::Tensor& sequence = *long_enough[size_t(torch::randint(int64_t(long_enough.size()), {1}).item<int64_t>())];
    const int64_t offset = torch::randint(sequence.size(0) - length + 1, {1}).item<int64_t>();
    windows.push_back(sequence.narrow(0, offset, length));
  }
  return torch::stack(windows);
}

DistillationLoss DecoderDistillation::loss(VqVaeImpl& student, const torch::Tensor& x, const torch::Tensor& tokens) {
  const int64_t batch = x.size(0);
  torch::Tensor corrupted, target, trusted, generated, generated_target;
  {
    torch::NoGradGuard no_grad;
    VqVae& teacher = teacher_.model();
    torch::Tensor drawn = tokens.flatten().index({torch::randint(tokens.numel(), tokens.sizes(), torch::kLong)});
    corrupted = torch::where(torch::rand(tokens.sizes()) < options_.replace, drawn, tokens);
    std::vector<torch::Tensor> read = {tokens, corrupted};
    if (!generated_.empty()) read.push_back(generated = generated_windows(batch, tokens.size(1)));
    torch::Tensor decoded = teacher->decode(torch::cat(read));
    target = decoded.narrow(0, batch, batch);
    if (generated.defined()) generated_target = decoded.narrow(0, 2 * batch, batch);
    // Root-relative joint positions (ric) of the teacher's reconstruction against the window's, in metres.
    const int64_t ric = FeatureLayout::kRic, ric_len = 3 * (kNumJoints - 1);
    const auto joints = [&](const torch::Tensor& normalised) {
      return (normalised * std_ + mean_).narrow(2, ric, ric_len).reshape({batch, x.size(1), kNumJoints - 1, 3});
    };
    torch::Tensor error_mm = 1000 * (joints(decoded.narrow(0, 0, batch)) - joints(x)).norm(2, -1).mean({1, 2});
    trusted = error_mm <= options_.max_teacher_error_mm;
  }
  DistillationLoss out;
  const int64_t kept = trusted.sum().item<int64_t>();
  out.distilled_share = static_cast<double>(kept) / batch;
  torch::Tensor rows = trusted.nonzero().squeeze(1);
  std::vector<torch::Tensor> inputs = {corrupted.index_select(0, rows)}, targets = {target.index_select(0, rows)};
  if (generated.defined()) {
    inputs.push_back(generated);
    targets.push_back(generated_target);
  }
  torch::Tensor input = torch::cat(inputs);
  if (input.size(0) == 0) {
    out.loss = torch::zeros({}, x.options());
    return out;
  }
  out.loss = torch::smooth_l1_loss(student.decode(input), torch::cat(targets));
  return out;
}

}  // namespace moddm
