// The data engine on a small run in the simulator: the dataset validates against the COCO
// structure and the project's schema, shards never overlap, a run killed part-way resumes to
// the same bytes as an uninterrupted one, and every positive grasp label replays to a lift.

#include "tools/data/data_engine.h"

#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <thread>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "nlohmann/json.hpp"
#include "services/reasoner/decision_json.h"

namespace clasp::data {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using ::testing::Contains;
using ::testing::HasSubstr;
using ::testing::IsEmpty;

constexpr int kShards = 2;

EngineConfig SmallConfig() {
  EngineConfig c;
  c.samples = 6;
  c.seed = 11;
  c.grasps_per_sample = 4;
  c.camera_px = 320;
  c.sensing = v1::SENSING_PROFILE_REALISTIC;
  c.min_objects = 2;
  c.max_objects = 4;
  return c;
}

std::string ReadFile(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

json ReadJsonFile(const fs::path& p) { return json::parse(ReadFile(p)); }

// Relative path -> bytes of every regular file under `dir`.
std::map<std::string, std::string> Snapshot(const fs::path& dir) {
  std::map<std::string, std::string> out;
  for (const fs::directory_entry& e : fs::recursive_directory_iterator(dir)) {
    if (e.is_regular_file()) out[fs::relative(e.path(), dir).string()] = ReadFile(e.path());
  }
  return out;
}

std::string JoinProblems(const DatasetSummary& s) {
  std::string out;
  for (const std::string& p : s.problems) absl::StrAppend(&out, p, "\n");
  return out;
}

class DataEngineTest : public ::testing::Test {
 protected:
  // One uninterrupted two-shard run shared by the tests.
  static void SetUpTestSuite() {
    root_ =
        new fs::path(fs::path(::testing::TempDir()) / absl::StrCat("clasp_data_test_", getpid()));
    fs::remove_all(*root_);
    const auto start = std::chrono::steady_clock::now();
    for (int shard = 0; shard < kShards; ++shard) {
      GenerateOptions o;
      o.config = SmallConfig();
      o.shard = shard;
      o.num_shards = kShards;
      o.out_dir = (*root_ / "A").string();
      o.threads = 2;
      absl::StatusOr<ShardReport> r = GenerateShard(o);
      ASSERT_TRUE(r.ok()) << r.status();
      ASSERT_EQ(r->generated, 3);
    }
    std::printf("generated %lld samples in %.1f s\n", static_cast<long long>(SmallConfig().samples),
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  static void TearDownTestSuite() {
    fs::remove_all(*root_);
    delete root_;
  }
  static fs::path A() { return *root_ / "A"; }
  static fs::path* root_;
};
fs::path* DataEngineTest::root_ = nullptr;

TEST_F(DataEngineTest, SmallRunValidatesAgainstCocoAndTheSchema) {
  absl::StatusOr<DatasetSummary> v = Validate(A().string());
  ASSERT_TRUE(v.ok()) << v.status();
  EXPECT_THAT(v->problems, IsEmpty()) << JoinProblems(*v);
  absl::StatusOr<DatasetSummary> m = Merge(A().string());
  ASSERT_TRUE(m.ok()) << m.status();
  std::printf("label balance: %s; %lld templates\n", FormatLabelBalance(m->labels).c_str(),
              static_cast<long long>(m->templates));
  EXPECT_EQ(m->samples, 6);
  EXPECT_EQ(m->grasp_labels, 6 * 4);
  EXPECT_GE(m->annotations, 6 * 2);  // at least the two smallest scenes' objects, all visible
  EXPECT_GE(m->labels[static_cast<int>(GraspOutcome::kSuccess)], 6);
  EXPECT_GE(m->templates, 6);
  // With the merged files present the dataset still validates.
  v = Validate(A().string());
  ASSERT_TRUE(v.ok());
  EXPECT_THAT(v->problems, IsEmpty()) << JoinProblems(*v);

  // The merged COCO file has the structure COCO tools read.
  const json coco = ReadJsonFile(A() / "coco.json");
  for (const char* key : {"info", "images", "annotations", "categories"}) {
    EXPECT_TRUE(coco.contains(key)) << key;
  }
  EXPECT_EQ(coco["categories"].size(), 15u);
  std::set<int> image_ids;
  for (const json& im : coco["images"]) {
    image_ids.insert(im["id"].get<int>());
    EXPECT_TRUE(fs::exists(A() / im["file_name"].get<std::string>())) << im.dump();
    EXPECT_EQ(im["width"].get<int>(), 320);
  }
  EXPECT_EQ(image_ids, (std::set<int>{1, 2, 3, 4, 5, 6}));
  std::set<std::int64_t> ann_ids;
  for (const json& a : coco["annotations"]) {
    EXPECT_TRUE(ann_ids.insert(a["id"].get<std::int64_t>()).second);
    EXPECT_EQ(a["segmentation"]["size"], json::array({320, 320}));
    std::int64_t sum = 0;
    for (const json& c : a["segmentation"]["counts"]) sum += c.get<std::int64_t>();
    EXPECT_EQ(sum, 320 * 320);
    EXPECT_EQ(a["bbox"].size(), 4u);
    EXPECT_GT(a["area"].get<std::int64_t>(), 0);
  }
  EXPECT_EQ(static_cast<std::int64_t>(ann_ids.size()), m->annotations);
  // Templates: OpenAI chat lines, the image a path under the root, the answer parseable.
  std::istringstream lines(ReadFile(A() / "templates.jsonl"));
  std::string line;
  int n = 0;
  while (std::getline(lines, line)) {
    const json t = json::parse(line);
    ASSERT_TRUE(t.contains("messages"));
    EXPECT_EQ(t["messages"][0]["role"], "system");
    EXPECT_EQ(t["messages"].back()["role"], "assistant");
    const std::string url = t["messages"][1]["content"][1]["image_url"]["url"];
    EXPECT_TRUE(fs::exists(A() / url)) << url;
    ++n;
  }
  EXPECT_EQ(n, m->templates);
  const json dataset = ReadJsonFile(A() / "dataset.json");
  EXPECT_EQ(dataset["label_balance"]["success"].get<std::int64_t>(),
            m->labels[static_cast<int>(GraspOutcome::kSuccess)]);
}

TEST_F(DataEngineTest, ValidateFindsABrokenAnnotation) {
  const fs::path copy = *root_ / "broken";
  fs::remove_all(copy);
  fs::copy(A(), copy, fs::copy_options::recursive);
  fs::remove(copy / "coco.json");
  const fs::path sample = copy / ShardDirName(1, kShards) / "samples" / SampleDirName(3);
  json coco = ReadJsonFile(sample / "coco.json");
  coco["annotations"][0]["area"] = coco["annotations"][0]["area"].get<int>() + 1;
  std::ofstream(sample / "coco.json") << coco.dump();
  fs::remove(sample / "templates.jsonl");
  absl::StatusOr<DatasetSummary> v = Validate(copy.string());
  ASSERT_TRUE(v.ok());
  EXPECT_THAT(v->problems, Contains(HasSubstr("sample 3: annotation 301 area")));
  EXPECT_THAT(v->problems, Contains(HasSubstr("sample 3: missing")));
  EXPECT_FALSE(Merge(copy.string()).ok());
  fs::remove_all(copy);
}

TEST_F(DataEngineTest, TwoShardsNeverOverlap) {
  // The index partition, for any shard count.
  for (int n = 1; n <= 7; ++n) {
    std::set<std::int64_t> all;
    for (int i = 0; i < n; ++i) {
      for (std::int64_t k : ShardIndices(20, i, n)) {
        EXPECT_EQ(k % n, i);
        EXPECT_TRUE(all.insert(k).second) << "sample " << k << " in two shards of " << n;
      }
    }
    EXPECT_EQ(all.size(), 20u);
  }
  // Scenes differ sample to sample.
  std::set<std::uint64_t> seeds;
  for (int k = 0; k < 1000; ++k) seeds.insert(SampleSpecFor(SmallConfig(), k).scene_seed);
  EXPECT_EQ(seeds.size(), 1000u);
  // The two generated shards hold disjoint samples that together are the dataset.
  std::set<std::string> seen;
  for (int shard = 0; shard < kShards; ++shard) {
    for (const fs::directory_entry& e :
         fs::directory_iterator(A() / ShardDirName(shard, kShards) / "samples")) {
      EXPECT_TRUE(seen.insert(e.path().filename().string()).second) << e.path();
    }
  }
  EXPECT_EQ(seen.size(), 6u);
  // A sample copied into the other shard is an overlap validate reports.
  const fs::path copy = *root_ / "overlap";
  fs::remove_all(copy);
  fs::copy(A(), copy, fs::copy_options::recursive);
  fs::remove(copy / "coco.json");
  fs::copy(copy / ShardDirName(0, kShards) / "samples" / SampleDirName(2),
           copy / ShardDirName(1, kShards) / "samples" / SampleDirName(2),
           fs::copy_options::recursive);
  absl::StatusOr<DatasetSummary> v = Validate(copy.string());
  ASSERT_TRUE(v.ok());
  EXPECT_THAT(v->problems, Contains(HasSubstr("sample 2 is in shard 1 but belongs to shard 0")));
  EXPECT_THAT(v->problems, Contains(HasSubstr("sample 2 is in both")));
  fs::remove_all(copy);
}

// Runs clasp-data with `args`; returns its pid.
pid_t Spawn(const std::vector<std::string>& args) {
  const char* bin_dir = std::getenv("CLASP_BIN_DIR");
  const std::string bin =
      std::string(bin_dir != nullptr ? bin_dir : CLASP_BIN_DIR_DEFAULT) + "/clasp-data";
  const pid_t pid = fork();
  if (pid == 0) {
    std::vector<char*> argv;
    argv.push_back(const_cast<char*>(bin.c_str()));
    for (const std::string& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    freopen("/dev/null", "w", stdout);
    freopen("/dev/null", "w", stderr);
    execv(bin.c_str(), argv.data());
    _exit(127);
  }
  return pid;
}

int CompleteSamples(const fs::path& samples) {
  int n = 0;
  if (!fs::exists(samples)) return 0;
  for (const fs::directory_entry& e : fs::directory_iterator(samples)) {
    n += !absl::StartsWith(e.path().filename().string(), ".tmp-");
  }
  return n;
}

TEST_F(DataEngineTest, ARunKilledPartWayResumesToTheSameDataset) {
  const fs::path b = *root_ / "B";
  fs::remove_all(b);
  const EngineConfig c = SmallConfig();
  const std::vector<std::string> args = {"generate",
                                         absl::StrCat("--out=", b.string()),
                                         "--shard=0",
                                         "--num-shards=2",
                                         absl::StrCat("--samples=", c.samples),
                                         absl::StrCat("--seed=", c.seed),
                                         "--grasps_per_sample=4",
                                         "--camera_px=320",
                                         "--sensing=realistic",
                                         "--min_objects=2",
                                         "--max_objects=4",
                                         "--quiet"};
  const fs::path samples = b / ShardDirName(0, kShards) / "samples";
  // Kill it (SIGKILL: no cleanup) once the first sample is complete.
  const pid_t pid = Spawn(args);
  ASSERT_GT(pid, 0);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while (CompleteSamples(samples) < 1 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  const int done_at_kill = CompleteSamples(samples);
  ASSERT_GE(done_at_kill, 1);
  ASSERT_LT(done_at_kill, 3) << "the run finished before it was killed";
  // A leftover of an interrupted sample, as a kill during its writing leaves.
  fs::create_directories(samples / ".tmp-00000004");
  std::ofstream(samples / ".tmp-00000004" / "frame.json") << "{";

  const pid_t resumed = Spawn(args);
  waitpid(resumed, &status, 0);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << status;
  const auto got = Snapshot(b / ShardDirName(0, kShards));
  const auto want = Snapshot(A() / ShardDirName(0, kShards));
  ASSERT_EQ(got.size(), want.size());
  for (const auto& [path, bytes] : want) {
    ASSERT_TRUE(got.count(path)) << path;
    EXPECT_TRUE(got.at(path) == bytes) << path << " differs after the resume";
  }
  fs::remove_all(b);
}

TEST_F(DataEngineTest, EveryPositiveGraspLabelReplaysToALift) {
  absl::StatusOr<std::unique_ptr<GraspLab>> lab = GraspLab::Start();
  ASSERT_TRUE(lab.ok()) << lab.status();
  int positives = 0;
  for (std::int64_t k = 0; k < SmallConfig().samples; ++k) {
    const fs::path dir =
        A() / ShardDirName(static_cast<int>(k % kShards), kShards) / "samples" / SampleDirName(k);
    const json frame = ReadJsonFile(dir / "frame.json");
    const json grasps = ReadJsonFile(dir / "grasps.json");
    // The scene from what the dataset stores.
    SceneRequest scene;
    scene.seed = frame["sample"]["scene_seed"].get<std::uint64_t>();
    for (const json& c : frame["classes"]) scene.classes.push_back(ObjectClassFromName(c));
    scene.sensing = frame["sample"]["sensing"] == "realistic" ? v1::SENSING_PROFILE_REALISTIC
                                                              : v1::SENSING_PROFILE_IDEAL;
    scene.camera_px = frame["camera"]["width_px"].get<int>();
    absl::StatusOr<Observation> obs = (*lab)->Observe(scene);
    ASSERT_TRUE(obs.ok()) << obs.status();
    for (const json& a : grasps["attempts"]) {
      if (a["outcome"] != "success") continue;
      absl::StatusOr<GraspDecision> d = reasoner::DecisionFromJson(a["decision"].dump());
      ASSERT_TRUE(d.ok()) << d.status();
      absl::StatusOr<AttemptResult> r = (*lab)->Attempt(scene, *obs, *d, /*truth_id=*/1);
      ASSERT_TRUE(r.ok()) << r.status();
      // Ground truth: held off the table by both fingers from the lift to the release.
      EXPECT_EQ(r->outcome, GraspOutcome::kSuccess) << "sample " << k << ": " << r->message;
      EXPECT_TRUE(r->lift_reached) << "sample " << k;
      EXPECT_TRUE(r->released || r->held_at_end) << "sample " << k;
      EXPECT_FALSE(r->dropped) << "sample " << k;
      ++positives;
    }
  }
  std::printf("%d positive labels replayed\n", positives);
  EXPECT_GE(positives, 6);
}

}  // namespace
}  // namespace clasp::data
