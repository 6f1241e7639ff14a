// Acclaim ASF/AMC motion capture (the CMU Graphics Lab's native format): an ASF skeleton file and
// AMC motion files, read into the BvhClip of bvh.h so that skeleton mapping, preparation and BVH
// export treat them as any other rig.
//
// Forward kinematics, CMU's convention: a bone's `axis` angles give its local frame C (for order
// XYZ, C = Rz * Ry * Rx: the first-named axis applied first); its AMC values give M, composed the
// same way in `dof` order; the bone's world rotation is W = W_parent * C * M * C^-1 and its tail
// is head + W * direction * length, where its head is the parent's tail (the root's position for
// the root's children). The root's C comes from its `orientation` in its `axis` order.
#pragma once
#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <vector>

#include "motion/bvh.h"

namespace moddm {

struct AsfBone {
  std::string name;
  int parent = -1;  // index into AsfSkeleton::bones; -1 for the root
  Eigen::Vector3d direction = Eigen::Vector3d::Zero();  // unit vector in world axes at rest
  double length = 0.0;                                  // ASF length units
  Eigen::Matrix3d axis = Eigen::Matrix3d::Identity();   // C, the bone's local frame
  // AMC values in file order: 0, 1, 2 translate along x, y, z (root only); 3, 4, 5 rotate about x, y, z.
  std::vector<int> dof;
  int first_value = 0;  // column of dof[0] in AmcMotion::values
};

struct AsfSkeleton {
  std::vector<AsfBone> bones;  // bones[0] is the root; parents come before their children
  double metres_per_unit = 0.0;
  bool degrees = true;  // `angle` of :units, for the axis angles and AMC values without :DEGREES/:RADIANS
  int num_values() const;  // AMC values per frame
};

struct AmcMotion {
  int64_t first_frame_number = 1;  // the AMC number of the first frame record (CMU's capture frame + 1)
  Eigen::MatrixXd values;          // frames x AsfSkeleton::num_values(): ASF length units and degrees
};

// Parsing throws std::runtime_error "<source>:<line>: what was wrong; what to do" for malformed input.
AsfSkeleton parse_asf(const std::string& text, const std::string& source_name);
AsfSkeleton read_asf(const std::string& path);
AmcMotion parse_amc(const std::string& text, const std::string& source_name, const AsfSkeleton& skeleton);
AmcMotion read_amc(const std::string& path, const AsfSkeleton& skeleton);

// The motion as a BVH clip in centimetres, Y up: one joint per bone at its head, named as in the
// ASF, with the local rotation C * M * C^-1 as Z, Y, X rotation channels (unwrapped over frames),
// position channels on the root, and End Sites at the tails of leaf bones. AMC stores no frame
// rate: `fps` is the capture's.
BvhClip amc_to_bvh(const AsfSkeleton& skeleton, const AmcMotion& motion, double fps);

}  // namespace moddm
