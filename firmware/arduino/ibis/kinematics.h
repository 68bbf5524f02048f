// IBIS camera-arm kinematics: joint state -> camera point and sight, and the per-command steps.
//
// Plain C++ (no Arduino headers) so that the same unit runs on the ATmega328P (where double is a
// 32-bit float) and on the host (64-bit double) for the tests and the shared vectors in
// firmware/vectors/ibis_kinematics.json. Lengths are inches, angles radians, as in the original
// IBIS firmware; the protocol converts to millimetres at the edge (docs/protocol.md).
#ifndef IBIS_KINEMATICS_H
#define IBIS_KINEMATICS_H

#include <stdint.h>

namespace ibis {

typedef double real;  // 32-bit on AVR, 64-bit on the host

// Base and bottom servo angles only ever move in steps of 0.02 rad from 1.57 and 2.97 rad, so they are
// held as integer centiradians: the same clamps happen on the AVR and the host, bit for bit.
struct Joints {
  int16_t base_crad;    // base servo (pan), 0.01 rad
  int16_t bottom_crad;  // bottom servo, 0.01 rad
  real top_rad;         // top servo, set by the inverse kinematics
  int16_t actuator_pos; // linear actuator command, servo degrees 40..145
};

// The arm's vertical plane: x forward from the bottom servo axis, y up, inches.
struct PlanarPose {
  real lower_x_in, lower_y_in;  // lower-arm end
  real upper_x_in, upper_y_in;  // upper-arm end
  real cam_x_in, cam_y_in;      // camera point = upper-arm end + sight (1 in along it)
  real sight_x, sight_y;        // unit sight vector
};

// Arm frame (docs/design.md, "Frames"): origin at the base servo axis, +x into the field, +y up, +z right.
struct ArmPose {
  real cam_mm[3];
  real sight[3];
};

const int16_t kAngleMinCrad = 17;    // 10 deg
const int16_t kAngleMaxCrad = 297;   // 170 deg
const real kAngleMinRad = 0.17;
const real kAngleMaxRad = 2.97;
const int16_t kActuatorPosMin = 40;
const int16_t kActuatorPosMax = 145;
const int16_t kStepCrad = 2;         // 0.02 rad per step
const real kStepIn = 0.25;           // upper-arm end displacement per step
const real kLowerArmIn = 7.8125;
const real kUpperOffsetIn = 1.5;     // the upper arm's side offset
const real kUpperBaseIn = 9.25;      // upper arm length at zero actuator extension
const real kLowerArmOffsetRad = 0.105;
const real kInchMm = 25.4;
const real kPi = 3.14159265358979323846;

// Limit bits, as in docs/protocol.md.
enum LimitBit : uint16_t {
  kBaseMin = 0x001, kBaseMax = 0x002,
  kBottomMin = 0x004, kBottomMax = 0x008,
  kTopMin = 0x010, kTopMax = 0x020,
  kActuatorMin = 0x040, kActuatorMax = 0x080,
  kUnreachable = 0x100,
};

// The pose after reset: top 0.17 rad, bottom 2.97 rad, base 1.57 rad, actuator at 40.
Joints start_joints();

inline real crad_to_rad(int16_t crad) { return crad * (real)0.01; }

// z[in] = 0.055 pos - 2.4761 (actuator calibration).
real actuator_z_in(int16_t pos);

PlanarPose forward(const Joints& joints);

// Rotates the planar camera point and sight by the pan angle phi = base - pi/2 into the arm frame, mm.
ArmPose arm_pose(const Joints& joints, const PlanarPose& planar);

// Limit bits of the joints that sit at a limit now.
uint16_t limits_now(const Joints& joints);

// True for the six move letters I O U D L R.
bool is_move(char move);

// One step of `move` (I O U D L R) from `joints`, clamped to the limits. Returns the limit bits of the
// clamps this step made; with kUnreachable set the joints are left unchanged. An unknown letter
// leaves the joints unchanged and returns 0.
uint16_t step(Joints& joints, char move);

// The same step, given forward(joints) already computed (saves the AVR a forward pass).
uint16_t step(Joints& joints, char move, const PlanarPose& now);

}  // namespace ibis

#endif
