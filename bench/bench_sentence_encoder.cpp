// What the pretrained sentence encoder adds to a generation: the time to encode one prompt (tokenizer + BERT
// forward; median, 90th percentile and slowest of 50 typical prompts, each encoded alone as a generation does) and
// the resident memory it adds (after loading, after encoding and at the peak) to a process that has loaded a motion
// model and generated with it, as a generation has. The budget is 30 ms and 120 MB.
// Usage: bench_sentence_encoder [ENCODER_DIR (default models/text_encoder)] [--model MODEL_DIR (default
//        models/default)] [--threads N (as moddm generate)]
#include <malloc.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "models/motion_generator.h"
#include "models/sentence_encoder.h"
#include "models/torch_runtime.h"

namespace {

// Resident memory (VmRSS) or its peak (VmHWM) of this process, in MB.
double memory_mb(const std::string& field) {
  std::ifstream status("/proc/self/status");
  for (std::string line; std::getline(status, line);)
    if (line.rfind(field + ":", 0) == 0) return std::stod(line.substr(field.size() + 1)) / 1024.0;
  return 0.0;
}

const std::vector<std::string> kPrompts = {
    "a person walks forward", "someone waves with the left hand", "a person runs forward, then stops",
    "the man bows politely", "a person kicks with the right leg", "someone dances energetically",
    "a person walks backwards slowly", "a person turns left while walking", "a tired person walks forward",
    "someone raises both hands above the head", "a person jumps up and down", "a person ambles along",
    "someone strides confidently forward", "a person jogs in place", "a person dashes ahead",
    "greets with a wave", "puts both hands up", "does a cartwheel", "plays the guitar", "rides a bicycle",
    "a person walks forward, then waves with the right hand; after that bows",
    "a man punches twice with his left fist and then steps back", "a woman walks in a circle clockwise",
    "the person crouches down and then stands up again", "someone walks to the right, then to the left",
    "a child skips happily forward", "an old man walks slowly with a limp", "a person sits down on a chair",
    "someone climbs stairs", "a person throws a ball with the right hand", "a person stretches both arms",
    "someone looks around nervously", "a person staggers as if drunk", "a person marches like a soldier",
    "a person runs in a zigzag", "someone tiptoes quietly forward", "a person spins around twice",
    "a person waves both hands excitedly", "someone salutes", "a person claps hands", "a person hops on one foot",
    "a person shuffles sideways to the left", "someone walks forward angrily", "a person moonwalks backwards",
    "a person does jumping jacks", "someone kneels down on one knee", "a person lifts something heavy",
    "a person sways from side to side", "someone slashes with a sword", "a person walks forward proudly"};

}  // namespace

int main(int argc, char** argv) {
  std::string dir = "models/text_encoder", model = "models/default";
  int threads = 0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--threads" && i + 1 < argc)
      threads = std::stoi(argv[++i]);
    else if (a == "--model" && i + 1 < argc)
      model = argv[++i];
    else
      dir = a;
  }
  try {
    threads = moddm::configure_generation_threads(threads);
    // LibTorch's start-up, its weight loader and kernels are not the encoder's: a generation has paid for them.
    moddm::GenerationRequest request;
    request.prompt = kPrompts[0];
    request.sampling.steps = 5;
    const auto generator = moddm::MotionGenerator::load(model);
    generator->generate(request);
    malloc_trim(0);                                // what the generator freed is not counted against the encoder
    std::ofstream("/proc/self/clear_refs") << "5";  // the peak from here on
    const double before = memory_mb("VmRSS");
    const auto encoder = moddm::SentenceEncoder::load(dir);
    const double loaded = memory_mb("VmRSS");
    encoder->encode({kPrompts[0]});  // first-call allocations out of the timings
    std::vector<double> ms;
    size_t tokens = 0;
    for (const std::string& prompt : kPrompts) {
      const auto start = std::chrono::steady_clock::now();
      encoder->encode({prompt});
      ms.push_back(1000.0 * std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
      tokens += encoder->token_ids(prompt).size();
    }
    std::sort(ms.begin(), ms.end());
    std::printf("sentence encoder %s after %s, %d thread(s): %zu prompts of %.1f tokens on average\n", dir.c_str(),
                model.c_str(), threads, kPrompts.size(), double(tokens) / double(kPrompts.size()));
    std::printf("per sentence: median %.2f ms, 90th percentile %.2f ms, slowest %.2f ms (budget 30 ms)\n",
                ms[ms.size() / 2], ms[ms.size() * 9 / 10], ms.back());
    std::printf("memory added: %.1f MB after loading, %.1f MB after encoding, peak %.1f MB (budget 120 MB)\n",
                loaded - before, memory_mb("VmRSS") - before, memory_mb("VmHWM") - before);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_sentence_encoder: %s\n", e.what());
    return 1;
  }
  return 0;
}
