#include "motion/motion_file.h"

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "motion/bvh.h"
#include "motion/feature_codec.h"
#include "motion/npy.h"
#include "motion/skeleton_map.h"

namespace moddm {

namespace {

// A JSON array of rows of `width` numbers as a matrix; a row of another width names itself.
Features json_rows(const nlohmann::json& array, int width, const char* what) {
  const auto rows = array.get<std::vector<std::vector<double>>>();
  Features out(Eigen::Index(rows.size()), width);  // the row-major matrix Joints and Features share
  for (size_t r = 0; r < rows.size(); ++r) {
    if (rows[r].size() != size_t(width))
      throw std::invalid_argument(std::string(what) + " row " + std::to_string(r) + " has " +
                                  std::to_string(rows[r].size()) + " values, not " + std::to_string(width));
    for (int c = 0; c < width; ++c) out(Eigen::Index(r), c) = rows[r][size_t(c)];
  }
  return out;
}

}  // namespace

MotionFile read_motion_file(const std::string& path) {
  const std::string ext = std::filesystem::path(path).extension().string();
  if (!std::filesystem::is_regular_file(path)) throw std::runtime_error(path + ": no such motion file");
  try {
    MotionFile out;
    Joints& joints = out.joints;
    if (ext == ".npy") {
      const NpyArray array = read_npy(path);
      if (array.shape.size() == 2 && array.shape[1] == kFeatureDim) {
        out.features = features_from_npy(array);
        joints = features_to_joints(out.features);
        return out;
      }
      joints = joints_from_npy(array);
    } else if (ext == ".bvh") {
      const BvhClip clip = read_bvh(path);
      joints = resample_joints(smpl_joints(clip, map_skeleton(clip), detect_axes(clip)), 1.0 / clip.frame_time, kFps);
    } else if (ext == ".json") {
      const nlohmann::json j = nlohmann::json::parse(std::ifstream(path));
      if (!j.contains("features") || !j["features"].is_array() || j["features"].empty())
        throw std::invalid_argument("a .json motion needs the \"features\" rows that `moddm generate --out x.json` writes");
      out.features = json_rows(j["features"], kFeatureDim, "feature");
      // The joints it was written with say where the motion stands (a continuation's joints are spliced).
      out.placed = j.contains("joints") && j["joints"].is_array() && j["joints"].size() == j["features"].size();
      if (!out.placed) {
        joints = features_to_joints(out.features);
        return out;
      }
      joints = json_rows(j["joints"], 3 * kNumJoints, "joint");
      validate_joints(joints, 1);
      return out;
    } else {
      throw std::invalid_argument("give a .npy (features or joints), a .bvh or a .json of `moddm generate` motion file");
    }
    validate_joints(joints, 2);
    out.features = joints_to_features(joints);
    joints.conservativeResize(out.features.rows(), Eigen::NoChange);  // row i of the features is frame i
    out.placed = true;
    return out;
  } catch (const std::exception& e) {
    const std::string what = e.what();
    if (what.rfind(path, 0) == 0) throw;
    throw std::invalid_argument(path + ": " + what);
  }
}

}  // namespace moddm
