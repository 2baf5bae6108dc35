// The data engine's configuration and shard options: bad values are INVALID_ARGUMENT naming
// the flag; a shard resumed with another config is FAILED_PRECONDITION; sample specs are a pure
// function of (config, index).

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <set>

#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"
#include "tools/data/data_engine.h"

namespace clasp::data {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::HasSubstr;

TEST(DataConfig, OutOfRangeValuesNameTheFlag) {
  EngineConfig c;
  c.samples = 0;
  EXPECT_THAT(ValidateConfig(c),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--samples 0")));
  c = {};
  c.grasps_per_sample = 17;
  EXPECT_THAT(ValidateConfig(c),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--grasps_per_sample 17")));
  c = {};
  c.camera_px = 32;
  EXPECT_THAT(ValidateConfig(c),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--camera_px 32")));
  c = {};
  c.min_objects = 5;
  c.max_objects = 3;
  EXPECT_THAT(ValidateConfig(c),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--min_objects 5")));
  EXPECT_TRUE(ValidateConfig(EngineConfig{}).ok());
}

TEST(DataConfig, ShardOptionsAreChecked) {
  GenerateOptions o;
  o.out_dir = ::testing::TempDir();
  o.num_shards = 4;
  o.shard = 4;
  EXPECT_THAT(GenerateShard(o).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--shard 4 is not in 0..3")));
  o.shard = 0;
  o.num_shards = 0;
  EXPECT_THAT(GenerateShard(o).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--num-shards 0")));
  o.num_shards = 1;
  o.out_dir = "";
  EXPECT_THAT(GenerateShard(o).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("--out")));
}

TEST(DataConfig, AShardMadeWithAnotherConfigIsNotResumed) {
  const std::filesystem::path root =
      std::filesystem::path(::testing::TempDir()) / absl::StrCat("clasp_data_config_", getpid());
  std::filesystem::remove_all(root);
  const std::filesystem::path shard = root / ShardDirName(0, 1);
  std::filesystem::create_directories(shard);
  std::ofstream(shard / "shard.json")
      << R"({"config": {"samples": 5}, "shard": 0, "num_shards": 1})";
  GenerateOptions o;
  o.out_dir = root.string();
  EXPECT_THAT(GenerateShard(o).status(),
              StatusIs(absl::StatusCode::kFailedPrecondition, HasSubstr("another config")));
  std::filesystem::remove_all(root);
}

TEST(DataConfig, SampleSpecsArePureAndCycleTheTargets) {
  EngineConfig c;
  c.seed = 3;
  const SampleSpec a = SampleSpecFor(c, 41);
  const SampleSpec b = SampleSpecFor(c, 41);
  EXPECT_EQ(a.scene_seed, b.scene_seed);
  EXPECT_EQ(a.classes, b.classes);
  EXPECT_EQ(a.instruction, b.instruction);
  EXPECT_THAT(a.instruction, HasSubstr(ObjectClassName(a.classes[0])));
  // Any 15 consecutive samples target every class once.
  std::set<ObjectClass> targets;
  for (int k = 100; k < 115; ++k) {
    const SampleSpec s = SampleSpecFor(c, k);
    targets.insert(s.classes[0]);
    EXPECT_GE(static_cast<int>(s.classes.size()), c.min_objects);
    EXPECT_LE(static_cast<int>(s.classes.size()), c.max_objects);
    EXPECT_EQ(std::set<ObjectClass>(s.classes.begin(), s.classes.end()).size(), s.classes.size());
  }
  EXPECT_EQ(targets.size(), 15u);
  EXPECT_NE(SampleSpecFor(c, 41).scene_seed, SampleSpecFor(EngineConfig{}, 41).scene_seed);
}

}  // namespace
}  // namespace clasp::data
