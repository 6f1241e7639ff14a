#include <gtest/gtest.h>

#include <sstream>
#include <stdexcept>

#include "training/trainer.h"

namespace moddm {
namespace {

void set_weights(torch::nn::Linear& layer, float w, float b) {
  const torch::NoGradGuard no_grad;
  layer->weight.fill_(w);
  layer->bias.fill_(b);
}

torch::nn::Linear two_weights(float w, float b) {
  torch::nn::Linear layer(torch::nn::LinearOptions(1, 1));
  set_weights(layer, w, b);
  return layer;
}

TEST(ParameterAverage, FollowsTheRampedDecayAndLendsItsAveragesOnlyWhileInUse) {
  auto layer = two_weights(1.0f, -1.0f);
  ParameterAverage average(*layer, 0.5);
  set_weights(layer, 3.0f, 1.0f);
  average.update(*layer);  // decay min(0.5, 1/10) = 0.1: 0.1 * 1 + 0.9 * 3
  set_weights(layer, 5.0f, 2.0f);
  average.update(*layer);  // decay min(0.5, 2/11): 2/11 * 2.8 + 9/11 * 5
  EXPECT_EQ(average.updates(), 2);
  for (int i = 0; i < 20; ++i) average.update(*layer);  // the decay reaches 0.5 from the 9th update on
  const double w2 = 2.0 / 11 * 2.8 + 9.0 / 11 * 5;
  double expected = w2;
  for (int n = 2; n < 22; ++n) {
    const double d = std::min(0.5, double(1 + n) / double(10 + n));
    expected = d * expected + (1 - d) * 5.0;
  }
  average.with_averages(*layer, [&] { EXPECT_NEAR(layer->weight.item<double>(), expected, 1e-5); });
  EXPECT_EQ(layer->weight.item<float>(), 5.0f);
  EXPECT_EQ(layer->bias.item<float>(), 2.0f);
  EXPECT_THROW(average.with_averages(*layer, [] { throw std::runtime_error("validation failed"); }), std::runtime_error);
  EXPECT_EQ(layer->weight.item<float>(), 5.0f) << "the trained weights are lost when the use of the averages throws";
  EXPECT_TRUE(layer->weight.requires_grad());
}

TEST(ParameterAverage, ACheckpointRestoresItAndOneWithoutItSaysSo) {
  auto layer = two_weights(1.0f, 1.0f);
  ParameterAverage average(*layer, 0.9);
  set_weights(layer, 2.0f, 4.0f);
  average.update(*layer);
  torch::serialize::OutputArchive out;
  average.write(out);
  std::ostringstream bytes;
  out.save_to(bytes);

  ParameterAverage restored(*layer, 0.9);
  std::istringstream in_bytes(bytes.str());
  torch::serialize::InputArchive in;
  in.load_from(in_bytes);
  ASSERT_TRUE(restored.read(in, "run/diffusion_checkpoint.pt"));
  EXPECT_EQ(restored.updates(), 1);
  restored.with_averages(*layer, [&] { EXPECT_NEAR(layer->bias.item<double>(), 0.1 * 1 + 0.9 * 4, 1e-6); });

  torch::serialize::OutputArchive none;
  none.write("step", torch::tensor(3));
  std::ostringstream none_bytes;
  none.save_to(none_bytes);
  std::istringstream none_in(none_bytes.str());
  torch::serialize::InputArchive without;
  without.load_from(none_in);
  EXPECT_FALSE(restored.read(without, "old/diffusion_checkpoint.pt"));

  torch::nn::Linear wider(torch::nn::LinearOptions(2, 1));
  ParameterAverage other(*wider, 0.9);
  std::istringstream again(bytes.str());
  torch::serialize::InputArchive mismatched;
  mismatched.load_from(again);
  try {
    other.read(mismatched, "run/diffusion_checkpoint.pt");
    ADD_FAILURE() << "an average of another model's shape was read";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("delete the checkpoint"), std::string::npos) << e.what();
  }
}

TEST(ParameterAverage, ADecayOutsideZeroToOneIsRefused) {
  auto layer = two_weights(0.0f, 0.0f);
  EXPECT_THROW(ParameterAverage(*layer, 1.0), std::invalid_argument);
  EXPECT_THROW(ParameterAverage(*layer, 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace moddm
