// Issue 11 diagnostic: which motion phase moves which object the arm is not carrying. Runs
// sort-the-table on seeded scenes (or the tight-clutter tasks) on the in-process stack, reads
// the simulator's ground truth before every ExecuteGrasp and after each of its phases, and
// prints every object other than the carried one (the one moved farthest over the call) that
// a phase moved by more than --report_m, with the phase, the distance and the rise.
//
//   controller_disturbance_diag [--tasks=10] [--seed=101] [--objects=6] [--clutter]
//       [--report_m=0.005]

#include <algorithm>
#include <cstdio>
#include <map>
#include <mutex>
#include <string>
#include <vector>

#include "absl/flags/flag.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "clasp/v1/simulator.grpc.pb.h"
#include "services/common/data_files.h"
#include "services/common/grpc/server.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/grpc/grpc_stages.h"
#include "services/perception/perceiver.h"
#include "tests/coordinator/sort_evaluation.h"
#include "tools/in_process_stack.h"

ABSL_FLAG(int, tasks, 10, "Sort tasks (one seeded scene each)");
ABSL_FLAG(int, objects, 6, "Objects per scene");
ABSL_FLAG(int64_t, seed, 101, "First scene seed");
ABSL_FLAG(bool, clutter, false, "Instead: the tight-clutter tasks (15 classes x 3)");
ABSL_FLAG(double, report_m, 0.005, "Report a phase's move of a non-carried object above this");

namespace clasp {
namespace {

struct Pose {
  Eigen::Vector3d p = Eigen::Vector3d::Zero();
  std::string label;
};
using Snapshot = std::map<int, Pose>;

Snapshot Read(v1::SimulatorService::Stub& sim, const std::string& session) {
  grpc::ClientContext ctx;
  v1::GetGroundTruthRequest req;
  req.set_session_id(session);
  v1::GetGroundTruthResponse gt;
  Snapshot out;
  if (!sim.GetGroundTruth(&ctx, req, &gt).ok()) return out;
  for (const v1::ObjectState& o : gt.objects()) {
    const auto& p = o.x_base_object().position_m();
    out[o.id()] = Pose{Eigen::Vector3d(p.x(), p.y(), p.z()), o.label()};
  }
  return out;
}

// Totals over the run: per phase, moves of non-carried objects > 1 cm (and > report_m).
struct Totals {
  std::map<std::string, int> over_1cm;
  std::map<std::string, int> over_report;
  int calls = 0;
  int disturbed_calls = 0;
};

class PhaseWatcher : public coordinator::Controller {
 public:
  PhaseWatcher(std::shared_ptr<coordinator::Controller> inner,
               std::shared_ptr<grpc::Channel> channel, std::string session, Totals* totals)
      : inner_(std::move(inner)),
        sim_(v1::SimulatorService::NewStub(channel)),
        session_(std::move(session)),
        totals_(totals) {}

  absl::StatusOr<coordinator::ExecutionResult> ExecuteGrasp(
      const GraspDecision& decision, const CameraModel& camera, const cv::Mat& depth,
      const Zone& zone, const coordinator::PlaceHints& place,
      const coordinator::ExecutionCallbacks& callbacks, absl::Time deadline,
      const coordinator::CancelToken& cancel) override {
    std::vector<std::pair<std::string, Snapshot>> snaps;
    snaps.emplace_back("START", Read(*sim_, session_));
    coordinator::ExecutionCallbacks watched = callbacks;
    watched.on_phase = [&](const coordinator::PhaseReport& r) {
      snaps.emplace_back(coordinator::MotionPhaseName(r.phase), Read(*sim_, session_));
      if (callbacks.on_phase) callbacks.on_phase(r);
    };
    absl::StatusOr<coordinator::ExecutionResult> result =
        inner_->ExecuteGrasp(decision, camera, depth, zone, place, watched, deadline, cancel);
    snaps.emplace_back("END", Read(*sim_, session_));
    Report(snaps, zone, result);
    return result;
  }
  absl::Status Sleep(absl::Time deadline, const coordinator::CancelToken& cancel) override {
    return inner_->Sleep(deadline, cancel);
  }
  absl::Status Stop() override { return inner_->Stop(); }

 private:
  void Report(const std::vector<std::pair<std::string, Snapshot>>& snaps, const Zone& zone,
              const absl::StatusOr<coordinator::ExecutionResult>& result) {
    const Snapshot& first = snaps.front().second;
    // The carried object: the one lifted highest above where it started (a rolling ball may
    // travel farther than it).
    int carried = -1;
    double highest = 0.02;
    for (const auto& [label, snap] : snaps) {
      for (const auto& [id, pose] : snap) {
        auto it = first.find(id);
        if (it != first.end() && pose.p.z() - it->second.p.z() > highest) {
          highest = pose.p.z() - it->second.p.z();
          carried = id;
        }
      }
    }
    ++totals_->calls;
    bool disturbed = false;
    const double report_m = absl::GetFlag(FLAGS_report_m);
    std::string lines;
    for (size_t k = 1; k < snaps.size(); ++k) {
      for (const auto& [id, pose] : snaps[k - 1].second) {
        if (id == carried) continue;
        auto it = snaps[k].second.find(id);
        if (it == snaps[k].second.end()) continue;
        const Eigen::Vector3d d = it->second.p - pose.p;
        const double xy = d.head<2>().norm();
        if (xy <= report_m) continue;
        ++totals_->over_report[snaps[k].first];
        if (xy > 0.01) {
          ++totals_->over_1cm[snaps[k].first];
          disturbed = true;
        }
        absl::StrAppendFormat(&lines,
                              "    %-9s moved %s (id %d) %.3f m (dz %+.3f) from (%.3f, %.3f)\n",
                              snaps[k].first, pose.label, id, xy, d.z(), pose.p.x(), pose.p.y());
      }
    }
    totals_->disturbed_calls += disturbed;
    if (lines.empty()) return;
    const auto c = first.find(carried);
    std::printf("  call %d: carrying %s (id %d) from (%.3f, %.3f) to zone %s%s\n%s", totals_->calls,
                c != first.end() ? c->second.label.c_str() : "?", carried,
                c != first.end() ? c->second.p.x() : 0.0, c != first.end() ? c->second.p.y() : 0.0,
                zone.name.c_str(),
                result.ok()
                    ? absl::StrCat(" ", result->success ? "ok" : "FAILED ", result->message).c_str()
                    : absl::StrCat(" error ", result.status().ToString()).c_str(),
                lines.c_str());
    std::fflush(stdout);
  }

  std::shared_ptr<coordinator::Controller> inner_;
  std::unique_ptr<v1::SimulatorService::Stub> sim_;
  const std::string session_;
  Totals* totals_;
};

int Main() {
  constexpr int kCameraPx = 512;
  absl::StatusOr<std::string> model = FindDataFile(CLASP_PERCEPTION_MODEL_NAME);
  if (!model.ok()) return std::fprintf(stderr, "%s\n", model.status().ToString().c_str()), 1;
  InProcessStackOptions options;
  absl::StatusOr<perception::Perceiver> perceiver = perception::Perceiver::FromModelFile(*model);
  if (!perceiver.ok())
    return std::fprintf(stderr, "%s\n", perceiver.status().ToString().c_str()), 1;
  options.perceiver = std::move(*perceiver);
  absl::StatusOr<std::unique_ptr<InProcessStack>> stack = InProcessStack::Start(std::move(options));
  if (!stack.ok()) return std::fprintf(stderr, "%s\n", stack.status().ToString().c_str()), 1;
  const std::shared_ptr<grpc::Channel>& self = (*stack)->channel();
  const coordinator::ServiceChannels channels{self, self, self, self, self};
  absl::StatusOr<coordinator::SimSession> session =
      coordinator::SimScenePreparer::CreateSession(self, kCameraPx);
  if (!session.ok()) return std::fprintf(stderr, "%s\n", session.status().ToString().c_str()), 1;
  coordinator::RobotStages stages =
      coordinator::SimRobotStages("sim-0", *session, channels, kCameraPx);
  Totals totals;
  stages.controller = std::make_shared<PhaseWatcher>(stages.controller, self, session->id, &totals);
  coordinator::LoopOptions loop;

  struct Task {
    v1::RobotSpec spec;
    std::string instruction, name;
  };
  std::vector<Task> tasks;
  if (absl::GetFlag(FLAGS_clutter)) {
    for (int c = 1; c <= kNumObjectClasses; ++c) {
      for (int variant = 0; variant < 3; ++variant) {
        const auto target = static_cast<ObjectClass>(c);
        const double gap_m = 0.003 + 0.0025 * variant;
        const std::string name = ObjectClassName(target);
        tasks.push_back({testing::SortEvaluation::ClutterScene(target, variant, gap_m),
                         absl::StrCat("put the ", name, " in its zone"),
                         absl::StrFormat("%s gap %.1f mm", name, 1000 * gap_m)});
      }
    }
  } else {
    for (int i = 0; i < absl::GetFlag(FLAGS_tasks); ++i) {
      const int64_t seed = absl::GetFlag(FLAGS_seed) + i;
      tasks.push_back({testing::SortEvaluation::RandomScene(seed, absl::GetFlag(FLAGS_objects)),
                       "put every object in its zone", absl::StrCat("seed ", seed)});
    }
  }
  for (const Task& t : tasks) {
    std::printf("%s\n", t.name.c_str());
    std::fflush(stdout);
    if (absl::Status s = stages.prepare(t.spec.SerializeAsString(), absl::Now() + absl::Minutes(1));
        !s.ok()) {
      std::printf("  setup: %s\n", s.ToString().c_str());
      continue;
    }
    absl::StatusOr<coordinator::LoopResult> r = coordinator::RunClosedLoop(
        stages, t.instruction, loop, nullptr, nullptr, coordinator::CancelToken());
    std::printf("  -> %s\n", r.ok() ? r->summary.c_str() : r.status().ToString().c_str());
  }
  std::printf("\n%d ExecuteGrasp calls, %d with a non-carried object moved > 1 cm\n", totals.calls,
              totals.disturbed_calls);
  for (const auto& [phase, n] : totals.over_report) {
    std::printf("  %-9s %3d moves > %.3f m, %3d > 1 cm\n", phase.c_str(), n,
                absl::GetFlag(FLAGS_report_m), totals.over_1cm[phase]);
  }
  return 0;
}

}  // namespace
}  // namespace clasp

int main(int argc, char** argv) {
  clasp::InitBinary(argc, argv, "controller_disturbance_diag",
                    "controller_disturbance_diag: which phase moves which object");
  return clasp::Main();
}
