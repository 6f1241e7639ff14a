// Keeping a fine-tuned decoder's output where the tokenizer it starts from was already right. A diffusion model
// generates token sequences that are not quite those the encoder writes (codes in new orders), and a decoder
// fine-tuned on reconstruction alone reads them differently from the one the diffusion model was trained with
// (docs/RESULTS.md, "The codes hold the jumps"). Each training window's nearest-code tokens, a share of them
// replaced by tokens drawn from the batch, are decoded by the frozen teacher and by the decoder in training; the
// loss is their distance, over the windows the teacher itself reconstructs well (elsewhere, as for motion it
// never learnt, there is nothing of it to keep). Windows of token sequences the diffusion model generated
// (scripts/sample_tokens.py) can be distilled beside them: exactly what the decoder will be asked to read.
#pragma once
#include <torch/torch.h>

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "models/vqvae.h"

namespace moddm {

struct DecoderDistillationOptions {
  std::string teacher;      // a tokenizer directory with the same encoder and codebook; empty: no distillation
  double weight = 1.0;      // of the distillation term in the training loss
  double replace = 0.25;    // share of each window's tokens replaced by tokens drawn from the batch
  // A window is distilled when the teacher reconstructs it within this root-relative joint error (mm).
  double max_teacher_error_mm = 40.0;
  // A file of generated token sequences, one per line: each batch also distils as many windows of them as it has
  // training windows (all of them: they have no motion to check the teacher against). Empty: none.
  std::string generated;
  bool enabled() const { return !teacher.empty(); }
  void validate() const;
  nlohmann::json to_json() const;
};

struct DistillationLoss {
  torch::Tensor loss;            // smooth L1 (normalised features) over the distilled windows; 0 when none
  double distilled_share = 0;    // of the batch's training windows
};

class DecoderDistillation {
 public:
  // Loads the teacher and checks that its encoder, codebook and normalisation are the student's, so that the
  // two decoders read the same codes, and reads the generated sequences. Throws naming what differs or is wrong.
  DecoderDistillation(const DecoderDistillationOptions& options, VqVaeImpl& student, const torch::Tensor& mean,
                      const torch::Tensor& std);
  // x: (B, T, 263) normalised training windows; tokens: (B, T/4) their nearest codes (VqLoss::tokens), which the
  // frozen encoder shares with the teacher's.
  DistillationLoss loss(VqVaeImpl& student, const torch::Tensor& x, const torch::Tensor& tokens);

 private:
  DecoderDistillationOptions options_;
  // Windows of `length` tokens drawn from the generated sequences at least that long, [count, length].
  torch::Tensor generated_windows(int64_t count, int64_t length) const;
  MotionTokenizer teacher_;
  torch::Tensor mean_, std_;
  std::vector<torch::Tensor> generated_;  // int64 [tokens] each
};

}  // namespace moddm
