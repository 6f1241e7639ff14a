// libFuzzer target: the input is an ASF skeleton, then a line "# AMC", then an AMC motion (the
// marker is a comment in both formats). parse_asf and parse_amc must return or throw
// std::runtime_error on any input, and a parsed motion must convert to a BVH clip that survives
// formatting, reparsing and forward kinematics.
#include <cstddef>
#include <cstdint>
#include <stdexcept>
#include <string>

#include "motion/asf_amc.h"
#include "motion/bvh.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  const size_t marker = text.find("\n# AMC\n");
  const std::string asf = text.substr(0, marker);
  const std::string amc = marker == std::string::npos ? std::string() : text.substr(marker + 7);
  moddm::AsfSkeleton skeleton;
  moddm::AmcMotion motion;
  try {
    skeleton = moddm::parse_asf(asf, "fuzz.asf");
    motion = moddm::parse_amc(amc, "fuzz.amc", skeleton);
  } catch (const std::runtime_error&) {
    return 0;
  }
  if (motion.values.size() < 100000) {
    const moddm::BvhClip clip = moddm::amc_to_bvh(skeleton, motion, 120.0);
    const moddm::BvhClip again = moddm::parse_bvh(moddm::format_bvh(clip), "formatted.bvh");
    if (again.motion != clip.motion || again.joints.size() != clip.joints.size()) __builtin_trap();
    moddm::world_positions(clip);
  }
  return 0;
}
