// IBIS kinematics, after the original IBIS Kinematics/InverseKinematics libraries (see kinematics.h).
#include "kinematics.h"

#include <math.h>

namespace ibis {

namespace {

int16_t clamp_crad(int16_t crad, uint16_t min_bit, uint16_t max_bit, uint16_t* clamps) {
  if (crad < kAngleMinCrad) {
    *clamps |= min_bit;
    return kAngleMinCrad;
  }
  if (crad > kAngleMaxCrad) {
    *clamps |= max_bit;
    return kAngleMaxCrad;
  }
  return crad;
}

}  // namespace

Joints start_joints() {
  Joints joints;
  joints.base_crad = 157;
  joints.bottom_crad = kAngleMaxCrad;
  joints.top_rad = kAngleMinRad;
  // The original keeps z = 0 in its state while the actuator sits at 40; we start consistent.
  joints.actuator_pos = kActuatorPosMin;
  return joints;
}

real actuator_z_in(int16_t pos) { return (real)0.055 * pos - (real)2.4761; }

PlanarPose forward(const Joints& joints) {
  PlanarPose pose;
  const real extension_in = kUpperBaseIn + actuator_z_in(joints.actuator_pos);
  const real lower_rad = crad_to_rad(joints.bottom_crad) - kLowerArmOffsetRad;
  pose.lower_x_in = kLowerArmIn * cos(lower_rad);
  pose.lower_y_in = kLowerArmIn * sin(lower_rad);
  const real upper_len_in = sqrt(kUpperOffsetIn * kUpperOffsetIn + extension_in * extension_in);
  const real upper_rad =
      kPi / 2 - atan(extension_in / kUpperOffsetIn) + joints.top_rad - kPi + lower_rad;
  pose.upper_x_in = pose.lower_x_in + upper_len_in * cos(upper_rad);
  pose.upper_y_in = pose.lower_y_in + upper_len_in * sin(upper_rad);
  const real cam_rad = atan(kUpperOffsetIn / extension_in);
  pose.sight_x = cos(-upper_rad + cam_rad);
  pose.sight_y = -sin(-upper_rad + cam_rad);
  pose.cam_x_in = pose.upper_x_in + pose.sight_x;
  pose.cam_y_in = pose.upper_y_in + pose.sight_y;
  return pose;
}

ArmPose arm_pose(const Joints& joints, const PlanarPose& planar) {
  // Panning left (base angle up) turns the arm's plane towards -z, the operator's left.
  const real pan_rad = crad_to_rad(joints.base_crad) - kPi / 2;
  const real c = cos(pan_rad);
  const real s = sin(pan_rad);
  ArmPose pose;
  pose.cam_mm[0] = kInchMm * planar.cam_x_in * c;
  pose.cam_mm[1] = kInchMm * planar.cam_y_in;
  pose.cam_mm[2] = -kInchMm * planar.cam_x_in * s;
  pose.sight[0] = planar.sight_x * c;
  pose.sight[1] = planar.sight_y;
  pose.sight[2] = -planar.sight_x * s;
  return pose;
}

uint16_t limits_now(const Joints& joints) {
  uint16_t bits = 0;
  if (joints.base_crad <= kAngleMinCrad) bits |= kBaseMin;
  if (joints.base_crad >= kAngleMaxCrad) bits |= kBaseMax;
  if (joints.bottom_crad <= kAngleMinCrad) bits |= kBottomMin;
  if (joints.bottom_crad >= kAngleMaxCrad) bits |= kBottomMax;
  if (joints.top_rad <= kAngleMinRad) bits |= kTopMin;
  if (joints.top_rad >= kAngleMaxRad) bits |= kTopMax;
  if (joints.actuator_pos <= kActuatorPosMin) bits |= kActuatorMin;
  if (joints.actuator_pos >= kActuatorPosMax) bits |= kActuatorMax;
  return bits;
}

bool is_move(char move) {
  return move == 'I' || move == 'O' || move == 'U' || move == 'D' || move == 'L' || move == 'R';
}

uint16_t step(Joints& joints, char move) { return step(joints, move, forward(joints)); }

uint16_t step(Joints& joints, char move, const PlanarPose& now) {
  uint16_t clamps = 0;
  if (move == 'L' || move == 'R') {
    const int16_t base = joints.base_crad + (move == 'L' ? kStepCrad : -kStepCrad);
    joints.base_crad = clamp_crad(base, kBaseMin, kBaseMax, &clamps);
    return clamps;
  }
  if (!is_move(move)) return 0;

  // Zoom and tilt move the bottom servo one step and ask the inverse kinematics to put the
  // upper-arm end 0.25 in further along x (zoom) or y (tilt).
  real target_x_in = now.upper_x_in;
  real target_y_in = now.upper_y_in;
  int16_t bottom = joints.bottom_crad;
  switch (move) {
    case 'I': bottom -= kStepCrad; target_x_in += kStepIn; break;
    case 'O': bottom += kStepCrad; target_x_in -= kStepIn; break;
    case 'U': bottom += kStepCrad; target_y_in += kStepIn; break;
    default:  bottom -= kStepCrad; target_y_in -= kStepIn; break;  // 'D'
  }
  bottom = clamp_crad(bottom, kBottomMin, kBottomMax, &clamps);
  const real bottom_rad = crad_to_rad(bottom);
  const real lower_rad = bottom_rad - kLowerArmOffsetRad;
  const real dx_in = target_x_in - kLowerArmIn * cos(lower_rad);
  const real dy_in = target_y_in - kLowerArmIn * sin(lower_rad);
  const real reach_sq = dx_in * dx_in + dy_in * dy_in;
  // No solution when the target is within the upper arm's side offset, or straight above/below
  // the lower-arm end (the original's plain atan divides by dx).
  if (!(reach_sq > kUpperOffsetIn * kUpperOffsetIn) || dx_in == 0) return kUnreachable;

  const real z_in = sqrt(reach_sq - kUpperOffsetIn * kUpperOffsetIn) - kUpperBaseIn;
  const real upper_rad = atan(dy_in / dx_in);  // plain atan, as the original
  real top_rad = upper_rad + kPi / 2 + atan((kUpperBaseIn + z_in) / kUpperOffsetIn) - bottom_rad +
                 kLowerArmOffsetRad;
  if (top_rad < kAngleMinRad) {
    top_rad = kAngleMinRad;
    clamps |= kTopMin;
  } else if (top_rad > kAngleMaxRad) {
    top_rad = kAngleMaxRad;
    clamps |= kTopMax;
  }
  // pos = 45.02 + 18.1818 z, truncated to an integer as the original's int assignment does.
  const real pos_raw = (real)45.02 + (real)18.1818 * z_in;
  int16_t pos;
  if (pos_raw < kActuatorPosMin) {
    pos = kActuatorPosMin;
    clamps |= kActuatorMin;
  } else if (pos_raw >= kActuatorPosMax + 1) {
    pos = kActuatorPosMax;
    clamps |= kActuatorMax;
  } else {
    pos = (int16_t)pos_raw;
  }
  joints.bottom_crad = bottom;
  joints.top_rad = top_rad;
  joints.actuator_pos = pos;
  return clamps;
}

}  // namespace ibis
