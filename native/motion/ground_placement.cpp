#include "motion/ground_placement.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace moddm {

namespace {

constexpr double kPi = 3.14159265358979323846;

Eigen::Vector3d joint(const Joints& j, Eigen::Index frame, int k) {
  return Eigen::Vector3d(j(frame, 3 * k), j(frame, 3 * k + 1), j(frame, 3 * k + 2));
}

void set_joint(Joints& j, Eigen::Index frame, int k, const Eigen::Vector3d& p) {
  j(frame, 3 * k) = p.x();
  j(frame, 3 * k + 1) = p.y();
  j(frame, 3 * k + 2) = p.z();
}

}  // namespace

Eigen::Vector3d GroundPlacement::apply(const Eigen::Vector3d& p) const {
  const double c = std::cos(yaw), s = std::sin(yaw);
  // A turn by yaw about +Y takes +Z towards +X.
  return {c * p.x() + s * p.z() + shift.x(), p.y(), -s * p.x() + c * p.z() + shift.y()};
}

GroundPlacement fit_ground_placement(const Joints& from, const Joints& to) {
  if (from.rows() != to.rows() || from.cols() != to.cols() || from.rows() == 0 || from.cols() % 3 != 0)
    throw std::invalid_argument("ground placement: both motions need the same frames and joints, got " +
                                std::to_string(from.rows()) + " and " + std::to_string(to.rows()) + " frames");
  // 2-D Procrustes on the x/z coordinates of every joint of every frame.
  const Eigen::Index n = from.rows() * (from.cols() / 3);
  Eigen::Vector2d mean_from(0, 0), mean_to(0, 0);
  for (Eigen::Index f = 0; f < from.rows(); ++f)
    for (Eigen::Index k = 0; k < from.cols() / 3; ++k) {
      mean_from += Eigen::Vector2d(from(f, 3 * k), from(f, 3 * k + 2));
      mean_to += Eigen::Vector2d(to(f, 3 * k), to(f, 3 * k + 2));
    }
  mean_from /= double(n);
  mean_to /= double(n);
  double dot = 0, cross = 0;
  for (Eigen::Index f = 0; f < from.rows(); ++f)
    for (Eigen::Index k = 0; k < from.cols() / 3; ++k) {
      const Eigen::Vector2d a = Eigen::Vector2d(from(f, 3 * k), from(f, 3 * k + 2)) - mean_from;
      const Eigen::Vector2d b = Eigen::Vector2d(to(f, 3 * k), to(f, 3 * k + 2)) - mean_to;
      dot += a.dot(b);
      cross += a.y() * b.x() - a.x() * b.y();  // (z, x) ordering: the turn from +Z towards +X is positive
    }
  GroundPlacement p;
  p.yaw = std::atan2(cross, dot);
  const Eigen::Vector3d turned = p.apply(Eigen::Vector3d(mean_from.x(), 0, mean_from.y()));
  p.shift = mean_to - Eigen::Vector2d(turned.x(), turned.z());
  return p;
}

Joints splice_motion(const Joints& timeline, const Joints& before, const Joints& after, int blend) {
  const Eigen::Index frames = timeline.rows(), nb = before.rows(), na = after.rows(), fresh = frames - nb - na;
  if (fresh < 0)
    throw std::invalid_argument("splice: the given motion has more frames (" + std::to_string(nb + na) +
                                ") than the generated timeline (" + std::to_string(frames) + ")");
  if ((nb > 0 && before.cols() != timeline.cols()) || (na > 0 && after.cols() != timeline.cols()))
    throw std::invalid_argument("splice: the given motion and the timeline need the same joints");
  if (blend < 1) throw std::invalid_argument("splice: blend at least one frame, got " + std::to_string(blend));
  if (nb == 0 && na == 0) return timeline;
  const Eigen::Index fb = std::min<Eigen::Index>(blend, nb), fa = std::min<Eigen::Index>(blend, na);
  const GroundPlacement first =
      nb > 0 ? fit_ground_placement(timeline.middleRows(nb - fb, fb), before.bottomRows(fb)) : GroundPlacement{};
  const GroundPlacement last =
      na > 0 ? fit_ground_placement(timeline.middleRows(nb + fresh, fa), after.topRows(fa)) : first;
  const GroundPlacement& start = nb > 0 ? first : last;
  double turn = last.yaw - start.yaw;
  turn -= 2 * kPi * std::round(turn / (2 * kPi));  // the shorter way round
  Joints out(frames, timeline.cols());
  const int count = int(timeline.cols() / 3);
  for (Eigen::Index f = 0; f < frames; ++f) {
    // Placement: the before fit up to the new frames, the after fit from the after part on, linear between.
    double w = 0.0;
    if (f >= nb + fresh) w = 1.0;
    else if (f >= nb) w = double(f - nb + 1) / double(fresh + 1);
    const Eigen::Vector3d pelvis = joint(timeline, f, 0);
    const Eigen::Vector3d at = (1 - w) * start.apply(pelvis) + w * last.apply(pelvis);
    GroundPlacement placement;
    placement.yaw = start.yaw + w * turn;
    const Eigen::Vector3d turned = placement.apply(pelvis);
    placement.shift = Eigen::Vector2d(at.x() - turned.x(), at.z() - turned.z());
    // Share of the generated frame: 0 in the given motion away from the seams, ramping across the blend frames.
    double generated = 1.0;
    Eigen::RowVectorXd given;
    if (f < nb) {
      generated = f < nb - fb ? 0.0 : double(f - (nb - fb) + 1) / double(fb + 1);
      given = before.row(f);
    } else if (f >= nb + fresh) {
      const Eigen::Index k = f - nb - fresh;
      generated = k >= fa ? 0.0 : 1.0 - double(k + 1) / double(fa + 1);
      given = after.row(k);
    }
    for (int k = 0; k < count; ++k) {
      Eigen::Vector3d p = placement.apply(joint(timeline, f, k));
      if (given.size() > 0) p = generated * p + (1.0 - generated) * given.segment<3>(3 * k).transpose();
      set_joint(out, f, k, p);
    }
  }
  return out;
}

}  // namespace moddm
