// libFuzzer target: parse_bvh must return or throw std::runtime_error on any input, and a parsed
// clip must survive formatting, reparsing and forward kinematics.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "motion/bvh.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  moddm::BvhClip clip;
  try {
    clip = moddm::parse_bvh(text, "fuzz.bvh");
  } catch (const std::runtime_error&) {
    return 0;
  }
  const moddm::BvhClip again = moddm::parse_bvh(moddm::format_bvh(clip), "formatted.bvh");
  if (again.motion != clip.motion || again.joints.size() != clip.joints.size()) __builtin_trap();
  if (clip.frames * static_cast<int64_t>(clip.joints.size()) < 100000) {
    moddm::world_positions(clip);
    moddm::local_rotations(clip);
    moddm::detect_axes(clip);
  }
  return 0;
}
