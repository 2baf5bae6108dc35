// One training path (issue 14): clasp-train-perception trains from a clasp-data dataset, and
// its in-memory path renders exactly the frames clasp-data writes. A tiny dataset is made with
// the engine, the trainer binary trains on it with every fourth sample held out, and the model
// it wrote is loaded and scored on the held-out frames of that dataset.

#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/perception/object_classifier.h"
#include "services/perception/training_data.h"
#include "tools/data/data_engine.h"
#include "tools/data/training_frames.h"

namespace clasp::data {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr int kSamples = 48;
constexpr int kHoldoutEvery = 4;  // samples 3, 7, 11, ... are held out

EngineConfig TinyConfig() {
  EngineConfig c;
  c.samples = kSamples;
  c.seed = 5;
  c.grasps_per_sample = 1;  // the frames are what is trained on; one grasp keeps it valid
  c.camera_px = 256;
  c.sensing = v1::SENSING_PROFILE_REALISTIC;
  c.min_objects = 2;
  c.max_objects = 4;
  c.geometric_prior = false;  // no classifier involved in making the data
  return c;
}

struct RunResult {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs `bin` with `args`, capturing its output.
RunResult RunTool(const std::string& bin, const std::vector<std::string>& args) {
  const char* bin_dir = std::getenv("CLASP_BIN_DIR");
  const std::string path =
      std::string(bin_dir != nullptr ? bin_dir : CLASP_BIN_DIR_DEFAULT) + "/" + bin;
  const fs::path log = fs::path(::testing::TempDir()) / absl::StrCat("train_log_", getpid());
  const pid_t pid = fork();
  if (pid == 0) {
    std::FILE* f = std::fopen(log.c_str(), "w");
    if (f != nullptr) {
      dup2(fileno(f), 1);
      dup2(fileno(f), 2);
    }
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(path.c_str()));
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(path.c_str(), argv.data());
    _exit(127);
  }
  RunResult r;
  int status = 0;
  waitpid(pid, &status, 0);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  std::ifstream in(log);
  std::stringstream ss;
  ss << in.rdbuf();
  r.output = ss.str();
  fs::remove(log);
  return r;
}

// Bytes of a matrix (NaN depth compares by bit pattern: both sides write quiet_NaN).
std::string Bytes(const cv::Mat& m) {
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  return std::string(reinterpret_cast<const char*>(c.data), c.total() * c.elemSize());
}

class TrainFromDatasetTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    root_ = new fs::path(fs::path(::testing::TempDir()) / absl::StrCat("clasp_train_", getpid()));
    fs::remove_all(*root_);
    const auto start = std::chrono::steady_clock::now();
    GenerateOptions o;
    o.config = TinyConfig();
    o.out_dir = Dataset().string();
    o.threads = 2;
    absl::StatusOr<ShardReport> r = GenerateShard(o);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_EQ(r->generated, kSamples);
    std::printf("generated %d samples in %.1f s\n", kSamples,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
  }
  static fs::path Dataset() { return *root_ / "dataset"; }
  static fs::path* root_;
};
fs::path* TrainFromDatasetTest::root_ = nullptr;

TEST_F(TrainFromDatasetTest, InMemoryFramesAreTheFramesTheEngineWrites) {
  absl::StatusOr<std::vector<DatasetSample>> samples = ListDatasetSamples(Dataset().string());
  ASSERT_TRUE(samples.ok()) << samples.status();
  ASSERT_EQ(samples->size(), static_cast<size_t>(kSamples));
  for (int k = 0; k < kSamples; ++k) EXPECT_EQ((*samples)[k].index, k);

  absl::StatusOr<std::unique_ptr<GraspLab>> lab = GraspLab::Start();
  ASSERT_TRUE(lab.ok()) << lab.status();
  const std::vector<std::int64_t> indices = {0, 5, 13};
  perception::FrameSource rendered = EngineFrameSource(lab->get(), TinyConfig(), indices);
  for (std::int64_t k : indices) {
    SCOPED_TRACE(absl::StrCat("sample ", k));
    absl::StatusOr<std::optional<perception::LabelledFrame>> mem = rendered();
    ASSERT_TRUE(mem.ok()) << mem.status();
    ASSERT_TRUE(mem->has_value());
    absl::StatusOr<perception::LabelledFrame> disk =
        perception::ReadLabelledFrame((*samples)[k].dir, "frame");
    ASSERT_TRUE(disk.ok()) << disk.status();
    const perception::LabelledFrame& m = **mem;
    EXPECT_EQ(m.classes, disk->classes);
    EXPECT_EQ(m.rgb.type(), disk->rgb.type());
    EXPECT_EQ(Bytes(m.rgb), Bytes(disk->rgb));
    EXPECT_EQ(m.depth.type(), disk->depth.type());
    EXPECT_EQ(Bytes(m.depth), Bytes(disk->depth));
    EXPECT_EQ(m.instance_ids.type(), disk->instance_ids.type());
    EXPECT_EQ(Bytes(m.instance_ids), Bytes(disk->instance_ids));
    EXPECT_EQ(m.camera.intrinsics.width_px, disk->camera.intrinsics.width_px);
    EXPECT_EQ(m.camera.intrinsics.fx_px, disk->camera.intrinsics.fx_px);
    EXPECT_EQ(m.camera.intrinsics.cx_px, disk->camera.intrinsics.cx_px);
    EXPECT_EQ(m.camera.X_BC.matrix(), disk->camera.X_BC.matrix());  // calibration error included
  }
  absl::StatusOr<std::optional<perception::LabelledFrame>> end = rendered();
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(end->has_value());
}

TEST_F(TrainFromDatasetTest, TrainsFromTheDatasetAndClassifiesItsHeldOutFrames) {
  const fs::path model = *root_ / "classifier.yml.gz";
  const RunResult run = RunTool("clasp-train-perception",
                                {"--dataset=" + Dataset().string(), "--out=" + model.string(),
                                 absl::StrCat("--holdout_every=", kHoldoutEvery)});
  ASSERT_EQ(run.exit_code, 0) << run.output;
  EXPECT_THAT(run.output, HasSubstr(absl::StrCat(kSamples, " samples of dataset")));
  EXPECT_THAT(run.output, HasSubstr("held-out accuracy"));

  absl::StatusOr<perception::ObjectClassifier> classifier =
      perception::ObjectClassifier::Load(model.string());
  ASSERT_TRUE(classifier.ok()) << classifier.status();
  absl::StatusOr<std::vector<DatasetSample>> samples = ListDatasetSamples(Dataset().string());
  ASSERT_TRUE(samples.ok()) << samples.status();
  std::vector<perception::TrainingSample> held;
  int frames = 0;
  for (const DatasetSample& s : *samples) {
    if (s.index % kHoldoutEvery != kHoldoutEvery - 1) continue;
    absl::StatusOr<perception::LabelledFrame> f = perception::ReadLabelledFrame(s.dir, "frame");
    ASSERT_TRUE(f.ok()) << f.status();
    absl::StatusOr<std::vector<perception::TrainingSample>> got =
        perception::SamplesFromFrame(*f, perception::HarvestOptions());
    ASSERT_TRUE(got.ok()) << got.status();
    held.insert(held.end(), got->begin(), got->end());
    ++frames;
  }
  ASSERT_EQ(frames, kSamples / kHoldoutEvery);
  ASSERT_GE(held.size(), 20u);
  absl::StatusOr<double> accuracy = classifier->Accuracy(held);
  ASSERT_TRUE(accuracy.ok()) << accuracy.status();
  std::printf("held-out accuracy %.3f over %zu segments of %d frames\n", *accuracy, held.size(),
              frames);
  // Measured 0.962 (75 of 78; deterministic: same dataset, same forest).
  EXPECT_GE(*accuracy, 0.95);
  // The trainer scored the same held-out frames the same way.
  EXPECT_THAT(run.output, HasSubstr(absl::StrFormat("held-out accuracy %.3f over %zu samples",
                                                    *accuracy, held.size())));
}

TEST_F(TrainFromDatasetTest, RefusesAnInvalidDatasetNamingThePath) {
  // Missing, empty, and a copy with one sample's instance image gone.
  const fs::path missing = *root_ / "no-such-dataset";
  absl::StatusOr<std::vector<DatasetSample>> s = ListDatasetSamples(missing.string());
  EXPECT_TRUE(absl::IsNotFound(s.status())) << s.status();
  EXPECT_THAT(std::string(s.status().message()), HasSubstr(missing.string()));

  const fs::path empty = *root_ / "empty";
  fs::create_directories(empty);
  s = ListDatasetSamples(empty.string());
  EXPECT_TRUE(absl::IsFailedPrecondition(s.status())) << s.status();
  EXPECT_THAT(std::string(s.status().message()), HasSubstr(empty.string()));

  const fs::path broken = *root_ / "broken";
  fs::copy(Dataset(), broken, fs::copy_options::recursive);
  absl::StatusOr<std::vector<DatasetSample>> all = ListDatasetSamples(broken.string());
  ASSERT_TRUE(all.ok()) << all.status();
  fs::remove(fs::path((*all)[2].dir) / "frame.ids.png");
  s = ListDatasetSamples(broken.string());
  EXPECT_TRUE(absl::IsFailedPrecondition(s.status())) << s.status();
  EXPECT_THAT(std::string(s.status().message()), HasSubstr(broken.string()));
  EXPECT_THAT(std::string(s.status().message()), HasSubstr("sample 2"));

  // The binary refuses it too, with the path in its error, and writes no model.
  const fs::path model = *root_ / "refused.yml.gz";
  const RunResult run = RunTool("clasp-train-perception",
                                {"--dataset=" + broken.string(), "--out=" + model.string()});
  EXPECT_NE(run.exit_code, 0);
  EXPECT_THAT(run.output, HasSubstr(broken.string()));
  EXPECT_THAT(run.output, HasSubstr("not a valid clasp-data dataset"));
  EXPECT_FALSE(fs::exists(model));
}

}  // namespace
}  // namespace clasp::data
