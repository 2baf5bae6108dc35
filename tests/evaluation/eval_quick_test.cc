// `clasp-eval --quick` (the CI size) runs end to end and writes the results folder: the
// tables, one CSV row and one JSON record per trial, the charts and episode images, with the
// trials' ground truth in them.

#include <dirent.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace {

using ::testing::HasSubstr;

std::string Read(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

bool Exists(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && st.st_size > 0;
}

TEST(EvalQuickTest, QuickRunWritesTheResultsFolder) {
  const char* bin = std::getenv("CLASP_BIN_DIR");
  ASSERT_NE(bin, nullptr) << "CLASP_BIN_DIR is not set (run through ctest)";
  const char* tmp = std::getenv("TMPDIR");
  const std::string out =
      absl::StrCat(tmp != nullptr ? tmp : "/tmp", "/clasp_eval_quick_", ::getpid());
  const std::string cmd =
      absl::StrCat(bin, "/clasp-eval --quick -j 2 --latency_time_scale=0.002 --out=", out, " > ",
                   out, ".log 2>&1");
  ASSERT_EQ(std::system(cmd.c_str()), 0) << Read(out + ".log");

  const std::string md = Read(out + "/README.md");
  EXPECT_THAT(md, HasSubstr("## Component ablation (paper Table III)"));
  EXPECT_THAT(md, HasSubstr("| P+R+H+J (paper) |"));
  EXPECT_THAT(md, HasSubstr("## Method comparison"));
  EXPECT_THAT(md, HasSubstr("## Categorisation (paper Table V)"));
  EXPECT_THAT(md, HasSubstr("## Latency (paper Table IV)"));
  EXPECT_THAT(md, HasSubstr("said SUCCEEDED, was not"));
  EXPECT_THAT(md, HasSubstr("VLM reasoner skipped"));

  // 2 configs x 3 objects + 4 methods x 3 objects + 1 sort task.
  const std::vector<std::string> rows =
      absl::StrSplit(Read(out + "/trials.csv"), '\n', absl::SkipEmpty());
  ASSERT_EQ(rows.size(), 1u + 6u + 12u + 1u);
  int clasp_successes = 0;
  for (const std::string& row : rows) {
    const std::vector<std::string> f = absl::StrSplit(row, ',');
    // experiment, config, ..., truth_success is column 14.
    if (f[0] == "ablation" && f[1] == "P+R+H+J" && f[14] == "1") ++clasp_successes;
  }
  // Measured 3/3 (ideal sensing).
  EXPECT_GE(clasp_successes, 2);
  EXPECT_THAT(Read(out + "/trials.json"), HasSubstr("\"truth_success\""));
  EXPECT_TRUE(Exists(out + "/success_by_object.png"));
  EXPECT_TRUE(Exists(out + "/success_vs_attempts.png"));
  EXPECT_TRUE(Exists(out + "/latency_vs_vlm_delay.png"));
  EXPECT_TRUE(Exists(out + "/latency.csv"));
  int episodes = 0;
  if (DIR* d = ::opendir((out + "/episodes").c_str())) {
    while (const dirent* e = ::readdir(d)) episodes += absl::EndsWith(e->d_name, ".jpg");
    ::closedir(d);
  }
  EXPECT_GE(episodes, 1);
  std::system(absl::StrCat("rm -rf ", out, " ", out, ".log").c_str());
}

}  // namespace
