#include "motion/foot_contacts.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace moddm {
namespace {

using Vec3 = Eigen::Vector3d;

struct Leg {
  int hip, knee, ankle, toe;
  int heel_channel, toe_channel;
};
constexpr Leg kLegs[2] = {{LeftHip, LeftKnee, LeftAnkle, LeftFoot, 0, 1}, {RightHip, RightKnee, RightAnkle, RightFoot, 2, 3}};

Vec3 at(const Joints& joints, Eigen::Index t, int j) { return joints.row(t).segment<3>(3 * j).transpose(); }

// Knee and reached ankle of a leg of the given lengths aiming at `target` (Y up), bending in the original
// knee's plane.
std::pair<Vec3, Vec3> two_bone(const Vec3& hip, const Vec3& knee, const Vec3& target, double upper, double lower) {
  const double longest = upper + lower - 1e-6;
  Vec3 to_target = target - hip;
  const double across = std::hypot(to_target.x(), to_target.z());
  // Out of reach: lift the ankle (a few millimetres) rather than let it slide.
  if (to_target.norm() > longest && across < longest) to_target.y() = -std::sqrt(longest * longest - across * across);
  const double distance = to_target.norm();
  const double reach = std::clamp(distance, std::abs(upper - lower) + 1e-6, longest);
  const Vec3 axis = to_target / std::max(distance, 1e-9);
  const double along = (upper * upper - lower * lower + reach * reach) / (2.0 * reach);
  const double height = std::sqrt(std::max(upper * upper - along * along, 0.0));
  Vec3 bend = (knee - hip) - (knee - hip).dot(axis) * axis;
  bend = bend.norm() > 1e-9 ? Vec3(bend.normalized()) : Vec3(0, 0, 1);  // straight leg: bend forward (+Z)
  return {hip + axis * along + bend * height, hip + axis * reach};
}

double eased(int released) { return 1.0 - double(released) / FootCleanup::kReleaseFrames; }

}  // namespace

Joints pin_feet(const Joints& raw, const FootContacts& contact_values) {
  if (contact_values.rows() != raw.rows())
    throw std::invalid_argument("pin_feet: " + std::to_string(contact_values.rows()) + " contact rows for " +
                                std::to_string(raw.rows()) + " joint frames; give one row of 4 contacts per frame");
  const Eigen::Index frames = raw.rows();
  Joints joints = raw;
  auto down = [&](Eigen::Index t, int channel) { return contact_values(t, channel) > 0.5; };
  for (const Leg& leg : kLegs) {
    std::vector<Vec3> offsets(frames, Vec3::Zero());  // added to the ankle (and so the toe)
    std::vector<Vec3> turns(frames, Vec3::Zero());    // added to the ankle -> toe vector
    // Where the held point (ankle or toe) sits at frame t before the hold moves it.
    auto pivot_at = [&](Eigen::Index t, int joint) {
      return joint == leg.ankle ? at(raw, t, leg.ankle) : Vec3(at(raw, t, joint) + turns[t]);
    };
    std::optional<int> pivot;
    std::optional<Vec3> flat;
    Vec3 anchor = Vec3::Zero();
    int released = FootCleanup::kReleaseFrames, turned = FootCleanup::kReleaseFrames;
    for (Eigen::Index t = 0; t < frames; ++t) {
      const bool heel = down(t, leg.heel_channel), toe_down = down(t, leg.toe_channel);
      const Vec3 foot = at(raw, t, leg.toe) - at(raw, t, leg.ankle);
      if (heel && toe_down) {
        if (!flat) flat = foot + (t > 0 ? turns[t - 1] : Vec3::Zero());
        turns[t] = *flat - foot;
        turned = 0;
        const double stray = turns[t].norm() / std::max(foot.norm(), 1e-9);
        if (stray > FootCleanup::kMaxTurn) {  // the foot turns with the motion beyond kMaxTurn
          turns[t] *= FootCleanup::kMaxTurn / stray;
          flat = foot + turns[t];
        }
      } else {
        flat.reset();
        if (turned < FootCleanup::kReleaseFrames && t > 0) turns[t] = turns[t - 1] * eased(++turned);
      }
      const std::optional<int> planted =
          heel ? std::optional<int>(leg.ankle) : toe_down ? std::optional<int>(leg.toe) : std::nullopt;
      if (planted) {
        const Vec3 position = pivot_at(t, *planted);
        if (planted != pivot) {
          const Vec3 previous = t > 0 ? offsets[t - 1] : Vec3::Zero();
          const bool new_was_down = t > 0 && down(t - 1, *planted == leg.ankle ? leg.heel_channel : leg.toe_channel);
          if (new_was_down)  // heel lifts, the toe was down too: the toe stays where it was
            anchor = pivot_at(t - 1, *planted) + previous;
          else if (pivot)  // heel lands while the toe is down: the toe stays put
            anchor = position + previous + pivot_at(t - 1, *pivot) - pivot_at(t, *pivot);
          else  // a fresh landing starts from the offset still easing out: no jump
            anchor = position + previous;
          pivot = planted;
        }
        offsets[t] = anchor - position;
        offsets[t].y() = 0.0;
        const double stray = offsets[t].norm();
        if (stray > FootCleanup::kMaxHold) {  // the hold gives: the anchor follows the motion at the limit
          offsets[t] *= FootCleanup::kMaxHold / stray;
          anchor = position + offsets[t];
        }
        released = 0;
      } else {
        pivot.reset();
        if (released < FootCleanup::kReleaseFrames && t > 0) offsets[t] = offsets[t - 1] * eased(++released);
      }
    }
    for (Eigen::Index t = 0; t < frames; ++t) {
      if (offsets[t].isZero(0.0) && turns[t].isZero(0.0)) continue;
      const Vec3 hip = at(raw, t, leg.hip), knee = at(raw, t, leg.knee), ankle = at(raw, t, leg.ankle);
      const Vec3 foot = at(raw, t, leg.toe) - ankle, turned_foot = foot + turns[t];
      const auto [new_knee, new_ankle] = two_bone(hip, knee, ankle + offsets[t], (knee - hip).norm(), (ankle - knee).norm());
      joints.row(t).segment<3>(3 * leg.knee) = new_knee.transpose();
      joints.row(t).segment<3>(3 * leg.ankle) = new_ankle.transpose();
      joints.row(t).segment<3>(3 * leg.toe) = (new_ankle + turned_foot * (foot.norm() / turned_foot.norm())).transpose();
    }
  }
  return joints;
}

}  // namespace moddm
