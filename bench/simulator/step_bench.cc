// Physics throughput: an 8-object scene with the arm moving and an object held. Prints
// physics steps per second and the real-time factor (simulated / wall-clock seconds).
#include <time.h>

#include <chrono>
#include <cstdio>

#include "services/common/robot/kinematics.h"
#include "services/simulator/object_catalog.h"
#include "services/simulator/world.h"
#include "tests/simulator/grasp_script.h"

namespace clasp::sim {
namespace {

// CPU time of this thread: the figure does not depend on other load on the machine.
struct ThreadCpuClock {
  using duration = std::chrono::nanoseconds;
  using time_point = std::chrono::time_point<ThreadCpuClock>;
  static time_point now() {
    timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return time_point(duration(ts.tv_sec * 1000000000LL + ts.tv_nsec));
  }
};

int Run(WorldOptions options, const char* label) {
  using Clock = ThreadCpuClock;
  double held_wall_s = 0.0, all_wall_s = 0.0;
  long held_steps = 0, all_steps = 0, held_ok = 0;
  constexpr int kEpisodes = 6;
  for (int episode = 0; episode < kEpisodes; ++episode) {
    World world(options);
    ResetRequest req;
    req.seed = 100 + episode;
    req.class_names = {"cuboid", "banana", "hammer", "duck", "lego", "pliers", "ball", "pear"};
    req.episode = EpisodeKind::kPutOn;
    if (!world.Reset(req).ok()) return 1;
    const ObjectModel& m = CatalogModel(ObjectClass::kCuboid);
    // Pick (approach, close, lift, hold, transport): timed as "all".
    const auto t0 = Clock::now();
    auto out = testing::ScriptedPick(world, 1, m.grasp.p_OF, m.grasp.jaw_yaw_O_rad);
    const auto t1 = Clock::now();
    if (!out.ok()) return 1;
    held_ok += out->held_after_transport;
    const int after_pick = world.GetGroundTruth()->control_step;
    // Carry the held object back and forth with the waist until the budget is spent.
    robot::JointVector q = world.GetGroundTruth()->joints.position_rad;
    int k = 0;
    const auto t2 = Clock::now();
    while (world.GetGroundTruth()->control_step < StepBudget(EpisodeKind::kPutOn)) {
      ArmGoal cmd;
      cmd.position_rad = q;
      cmd.position_rad[robot::kWaist] += ((k++ / 8) % 2 == 0) ? 0.5 : -0.5;
      cmd.gripper = {GripperCommand::Mode::kClose, 1.0};
      if (!world.StepControl(cmd).ok()) return 1;
    }
    const auto t3 = Clock::now();
    const int steps_after = StepBudget(EpisodeKind::kPutOn) - after_pick;
    held_wall_s += std::chrono::duration<double>(t3 - t2).count();
    held_steps += static_cast<long>(steps_after) * kPhysicsStepsPerControl;
    all_wall_s += std::chrono::duration<double>((t1 - t0) + (t3 - t2)).count();
    all_steps += static_cast<long>(StepBudget(EpisodeKind::kPutOn)) * kPhysicsStepsPerControl;
    std::printf("episode %d: held at end: %s\n", episode,
                world.GetGroundTruth()->held_object_id == 1 ? "yes" : "no");
  }
  std::printf(
      "%s (thread CPU time)\n8 objects, arm moving, object held: %.0f physics steps/s, "
      "real-time factor %.1fx\n",
      label, held_steps / held_wall_s, held_steps * kPhysicsDt_s / held_wall_s);
  std::printf(
      "whole episodes (approach, grasp, lift, carry): %.0f physics steps/s, "
      "real-time factor %.1fx (%ld picks held after transport of %d)\n",
      all_steps / all_wall_s, all_steps * kPhysicsDt_s / all_wall_s, held_ok, kEpisodes);
  return 0;
}

}  // namespace
}  // namespace clasp::sim

// Before and after issue 12 in one run: the kinematic arm with unlimited torque, then the
// servo-limited arm (contact loads, stalls) that the simulator now uses.
int main() {
  using clasp::sim::ArmModel;
  if (int rc = clasp::sim::Run({ArmModel::kUnlimited}, "before: unlimited kinematic arm"); rc != 0)
    return rc;
  return clasp::sim::Run({ArmModel::kServoLimited}, "after: servo-limited arm");
}
