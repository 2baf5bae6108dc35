// Nothing of a task outlives it: once RunClosedLoop has returned, no frame it captured is still
// referenced (issue 19: in ASYNC sorts each next-object plan kept its before-frame P and
// perception, ~2 MB at 512², through a reference cycle between the plan and its own future;
// the coordinator's heap grew ~140 KB per task in the soak).

#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/coordinator/closed_loop.h"
#include "services/coordinator/worker_pool.h"
#include "tests/coordinator/fake_stages.h"
#include "tests/coordinator/recording_sink.h"

namespace clasp::coordinator {
namespace {

// Captures through another camera, giving every frame pixels of its own and keeping a
// reference to them, so that the test can tell whether anyone else still holds a frame.
class KeepingCamera : public Camera {
 public:
  explicit KeepingCamera(std::shared_ptr<Camera> inner) : inner_(std::move(inner)) {}
  absl::StatusOr<Frame> Capture(absl::Time deadline, const CancelToken& cancel) override {
    absl::StatusOr<Frame> frame = inner_->Capture(deadline, cancel);
    if (!frame.ok()) return frame;
    frame->rgb = frame->rgb.clone();
    std::lock_guard<std::mutex> lock(mu_);
    kept_.push_back(frame->rgb);
    return frame;
  }
  // Captured frames still referenced by anyone but this camera.
  int HeldElsewhere() const {
    std::lock_guard<std::mutex> lock(mu_);
    int held = 0;
    for (const cv::Mat& m : kept_) held += m.u != nullptr && m.u->refcount > 1;
    return held;
  }
  int captured() const {
    std::lock_guard<std::mutex> lock(mu_);
    return static_cast<int>(kept_.size());
  }

 private:
  std::shared_ptr<Camera> inner_;
  mutable std::mutex mu_;
  std::vector<cv::Mat> kept_;
};

class LoopMemory : public ::testing::TestWithParam<Policy> {};

TEST_P(LoopMemory, NoFrameOutlivesTheTask) {
  WorkerPool pool(2);
  for (const char* instruction : {"sort the table", "put the hammer in the tools zone"}) {
    SCOPED_TRACE(instruction);
    // The first grasp of every object misses: re-reasoning, judging and P = Q get their turn.
    std::vector<fakes::FakeObject> objects = fakes::RowOfObjects(4, 10);
    for (fakes::FakeObject& o : objects) o.script = {fakes::GraspScript::kMiss};
    auto world = std::make_shared<fakes::FakeWorld>(std::move(objects), fakes::DefaultZones(),
                                                    fakes::FakeLatencies{});
    RobotStages stages = world->MakeStages("r1");
    auto camera = std::make_shared<KeepingCamera>(stages.camera);
    stages.camera = camera;
    LoopOptions options;
    options.policy = GetParam();
    fakes::RecordingSink sink;
    absl::StatusOr<LoopResult> result =
        RunClosedLoop(stages, instruction, options, &sink, &pool, CancelToken());
    ASSERT_TRUE(result.ok()) << result.status();
    ASSERT_TRUE(result->succeeded) << result->summary;
    ASSERT_GE(camera->captured(), 2);
    // A pool worker drops its job (and a future's shared state, which can hold a discarded
    // plan's frame) a moment after publishing the result the loop waited for: give the
    // workers up to 1 s to let go. A frame kept by the task itself stays held.
    int held = camera->HeldElsewhere();
    for (const absl::Time give_up = absl::Now() + absl::Seconds(1);
         held > 0 && absl::Now() < give_up; held = camera->HeldElsewhere()) {
      absl::SleepFor(absl::Milliseconds(5));
    }
    EXPECT_EQ(held, 0) << "of " << camera->captured() << " frames";
  }
}

INSTANTIATE_TEST_SUITE_P(BothPolicies, LoopMemory,
                         ::testing::Values(Policy::kStreaming, Policy::kAsync),
                         [](const ::testing::TestParamInfo<Policy>& info) {
                           return std::string(PolicyName(info.param));
                         });

}  // namespace
}  // namespace clasp::coordinator
