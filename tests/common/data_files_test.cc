// The run-time data lookup: candidates from $CLASP_DATA_DIR or the binary's location, the
// build tree's staged data, and the errors that name every path tried.

#include "services/common/data_files.h"

#include <stdlib.h>

#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/status_matchers.h"

namespace clasp {
namespace {

using ::clasp::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

// Sets $CLASP_DATA_DIR for one test and restores the previous value.
class ScopedDataDir {
 public:
  explicit ScopedDataDir(const std::string& value) {
    if (const char* old = getenv(kDataDirEnvVar); old != nullptr) old_ = old;
    setenv(kDataDirEnvVar, value.c_str(), 1);
  }
  ~ScopedDataDir() {
    if (old_.has_value()) {
      setenv(kDataDirEnvVar, old_->c_str(), 1);
    } else {
      unsetenv(kDataDirEnvVar);
    }
  }

 private:
  std::optional<std::string> old_;
};

std::string MakeTempDir() {
  std::string pattern = ::testing::TempDir() + "data_files_XXXXXX";
  const char* made = mkdtemp(pattern.data());
  EXPECT_NE(made, nullptr);
  return pattern;
}

TEST(DataDirCandidatesTest, NextToTheBinaryWithoutTheOverride) {
  EXPECT_THAT(DataDirCandidates(std::nullopt, "/opt/clasp/bin/clasp-perception"),
              ElementsAre("/opt/clasp/share/clasp"));
  EXPECT_THAT(DataDirCandidates(std::nullopt, "/work/build/tests/some_test"),
              ElementsAre("/work/build/share/clasp"));
}

TEST(DataDirCandidatesTest, TheOverrideAloneWhenSet) {
  EXPECT_THAT(DataDirCandidates(std::string("/srv/clasp-data"), "/opt/clasp/bin/clasp"),
              ElementsAre("/srv/clasp-data"));
}

TEST(DataDirCandidatesTest, NoCandidateWithoutTheBinaryPath) {
  EXPECT_TRUE(DataDirCandidates(std::nullopt, "").empty());
}

TEST(FindDataFileTest, TheBuildTreeHoldsTheStagedModel) {
  // This test binary runs from BUILD/tests; the configure step staged BUILD/share/clasp.
  unsetenv(kDataDirEnvVar);
  absl::StatusOr<std::string> found = FindDataFile("perception/classifier.yml.gz");
  ASSERT_TRUE(found.ok()) << found.status();
  EXPECT_THAT(*found, HasSubstr("/share/clasp/perception/classifier.yml.gz"));
  EXPECT_TRUE(std::filesystem::is_regular_file(*found));
}

TEST(FindDataFileTest, TheOverrideDirectoryIsUsed) {
  const std::string dir = MakeTempDir();
  std::filesystem::create_directories(dir + "/perception");
  std::ofstream(dir + "/perception/model.bin") << "x";
  ScopedDataDir env(dir);
  absl::StatusOr<std::string> found = FindDataFile("perception/model.bin");
  ASSERT_TRUE(found.ok()) << found.status();
  EXPECT_EQ(*found, dir + "/perception/model.bin");
  std::filesystem::remove_all(dir);
}

TEST(FindDataFileTest, AMissingFileNamesThePathTriedAndTheOverride) {
  const std::string dir = MakeTempDir();
  ScopedDataDir env(dir);
  EXPECT_THAT(FindDataFile("perception/classifier.yml.gz"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("tried " + dir +
                                                              "/perception/classifier.yml.gz; set "
                                                              "CLASP_DATA_DIR=DIR")));
  std::filesystem::remove_all(dir);
}

TEST(ResolveDataFileFlagTest, PathNoneAndDefault) {
  EXPECT_EQ(*ResolveDataFileFlag("/m.yml.gz", "--model", "perception/x"), "/m.yml.gz");
  EXPECT_EQ(*ResolveDataFileFlag("none", "--model", "perception/x"), "");
  const std::string dir = MakeTempDir();
  ScopedDataDir env(dir);
  EXPECT_THAT(ResolveDataFileFlag("", "--model", "perception/x"),
              StatusIs(absl::StatusCode::kNotFound,
                       HasSubstr("--model: perception/x not found; tried " + dir)));
  EXPECT_THAT(ResolveDataFileFlag("", "--model", "perception/x"),
              StatusIs(absl::StatusCode::kNotFound, HasSubstr("--model=none")));
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace clasp
