// Object classifier: training on synthetic instances, accuracy on held-out scenes,
// save/load round trip, error paths; the dataset directory format round trip.

#include "services/perception/object_classifier.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>

#include <unistd.h>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "services/perception/training_data.h"
#include "tests/status_matchers.h"

namespace clasp::perception {
namespace {

using ::clasp::testing::IsOk;
using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

std::string TempPath(const std::string& name) {
  return (std::filesystem::temp_directory_path() / (name + "_" + std::to_string(::getpid())))
      .string();
}

// Shared across tests: training on 60 synthetic frames takes a couple of seconds.
class ClassifierTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    HarvestOptions harvest;
    auto train = CollectSamples(SyntheticFrameSource(60, 11, {512, 128}), harvest);
    ASSERT_TRUE(train.ok()) << train.status();
    train_ = new std::vector<TrainingSample>(*train);
    harvest.rgb_only_variant = false;
    auto test = CollectSamples(SyntheticFrameSource(16, 99, {512, 128}), harvest);
    ASSERT_TRUE(test.ok()) << test.status();
    test_ = new std::vector<TrainingSample>(*test);
    auto model = ObjectClassifier::Train(*train_);
    ASSERT_TRUE(model.ok()) << model.status();
    model_ = new ObjectClassifier(*model);
  }
  static void TearDownTestSuite() {
    delete train_;
    delete test_;
    delete model_;
  }
  static std::vector<TrainingSample>* train_;
  static std::vector<TrainingSample>* test_;
  static ObjectClassifier* model_;
};
std::vector<TrainingSample>* ClassifierTest::train_ = nullptr;
std::vector<TrainingSample>* ClassifierTest::test_ = nullptr;
ObjectClassifier* ClassifierTest::model_ = nullptr;

TEST_F(ClassifierTest, HarvestsLabelledSamplesOfEveryClass) {
  ASSERT_GT(train_->size(), 400u);
  std::set<ObjectClass> seen;
  std::map<ObjectClass, int> count;
  for (const auto& s : *train_) {
    seen.insert(s.label);
    ++count[s.label];
  }
  for (const auto& [c, n] : count) std::printf("%s: %d  ", ObjectClassName(c), n);
  std::printf("\n");
  EXPECT_EQ(seen.size(), 15u);
  EXPECT_EQ(seen.count(ObjectClass::kUnknown), 0u);
}

TEST_F(ClassifierTest, ClassifiesHeldOutSyntheticScenes) {
  ASSERT_GT(test_->size(), 50u);
  const auto accuracy = model_->Accuracy(*test_);
  ASSERT_TRUE(accuracy.ok()) << accuracy.status();
  std::printf("held-out synthetic accuracy (RGB-D, 512 and 128 px): %.3f over %zu instances\n",
              *accuracy, test_->size());
  EXPECT_GE(*accuracy, 0.85);
}

TEST_F(ClassifierTest, ScoresAreVoteSharesThatSumToOne) {
  const auto scores = model_->Score(test_->front().features);
  ASSERT_TRUE(scores.ok()) << scores.status();
  double total = 0;
  for (double s : *scores) {
    EXPECT_GE(s, 0.0);
    total += s;
  }
  EXPECT_NEAR(total, 1.0, 1e-9);
}

TEST_F(ClassifierTest, SaveLoadRoundTripGivesIdenticalScores) {
  const std::string path = TempPath("clasp_classifier") + ".yml.gz";
  ASSERT_THAT(model_->Save(path), IsOk());
  const auto loaded = ObjectClassifier::Load(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status();
  for (size_t i = 0; i < std::min<size_t>(test_->size(), 30); ++i) {
    const auto a = model_->Score((*test_)[i].features);
    const auto b = loaded->Score((*test_)[i].features);
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(*a, *b) << "sample " << i;
  }
  EXPECT_LT(std::filesystem::file_size(path), 2u << 20);  // a small model file
  std::filesystem::remove(path);
}

TEST_F(ClassifierTest, TrainingIsReproducible) {
  std::vector<TrainingSample> subset(train_->begin(), train_->begin() + 200);
  const auto a = ObjectClassifier::Train(subset);
  const auto b = ObjectClassifier::Train(subset);
  ASSERT_TRUE(a.ok() && b.ok());
  for (size_t i = 0; i < 20; ++i) {
    EXPECT_EQ(*a->Score((*test_)[i].features), *b->Score((*test_)[i].features));
  }
}

TEST(ClassifierErrorsTest, ReportsBadTrainingLoadAndUse) {
  EXPECT_THAT(ObjectClassifier::Train({}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("at least 2 samples")));
  TrainingSample s;
  s.label = ObjectClass::kBall;
  EXPECT_THAT(ObjectClassifier::Train({s, s}),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("2 distinct labels")));
  EXPECT_THAT(ObjectClassifier::Load("/nonexistent/model.yml"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("does not exist")));
  const std::string garbage = TempPath("clasp_garbage") + ".yml";
  std::ofstream(garbage) << "%YAML:1.0\nfoo: 1\n";
  EXPECT_FALSE(ObjectClassifier::Load(garbage).ok());
  std::filesystem::remove(garbage);
  const ObjectClassifier untrained;
  EXPECT_THAT(untrained.Score(FeatureVector{}),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("not trained")));
  EXPECT_THAT(untrained.Save("/tmp/x.yml"),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("untrained")));
}

TEST(TrainingDataTest, DatasetDirectoryRoundTrip) {
  auto source = SyntheticFrameSource(2, 5, {128});
  const auto frame = source();
  ASSERT_TRUE(frame.ok() && frame->has_value());
  const std::string dir = TempPath("clasp_dataset");
  ASSERT_THAT(WriteLabelledFrame(**frame, dir, "s0"), IsOk());
  const auto back = ReadLabelledFrame(dir, "s0");
  ASSERT_TRUE(back.ok()) << back.status();
  EXPECT_EQ(cv::norm(back->rgb, (*frame)->rgb, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::norm(back->instance_ids, (*frame)->instance_ids, cv::NORM_INF), 0.0);
  EXPECT_LT(cv::norm(back->depth, (*frame)->depth, cv::NORM_INF), 1e-4);
  EXPECT_EQ(back->classes, (*frame)->classes);
  EXPECT_TRUE(back->camera.X_BC.isApprox((*frame)->camera.X_BC, 1e-12));
  EXPECT_EQ(back->camera.intrinsics.fx_px, (*frame)->camera.intrinsics.fx_px);
  // The directory source yields the sample, then the end.
  auto dir_source = DirectoryFrameSource(dir);
  const auto first = dir_source();
  ASSERT_TRUE(first.ok() && first->has_value());
  EXPECT_EQ((*first)->classes, (*frame)->classes);
  const auto end = dir_source();
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(end->has_value());
  EXPECT_THAT(ReadLabelledFrame(dir, "missing"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("missing.json")));
  std::filesystem::remove_all(dir);
  EXPECT_THAT(DirectoryFrameSource("/nonexistent_dataset")().status(),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("does not exist")));
}

}  // namespace
}  // namespace clasp::perception
