#include "services/common/data_files.h"

#include <cstdlib>
#include <filesystem>
#include <system_error>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace clasp {

std::vector<std::string> DataDirCandidates(const std::optional<std::string>& data_dir_env,
                                           const std::string& exe_path) {
  if (data_dir_env.has_value()) return {*data_dir_env};
  if (exe_path.empty()) return {};
  const std::filesystem::path bin_dir = std::filesystem::path(exe_path).parent_path();
  return {(bin_dir / ".." / "share" / "clasp").lexically_normal().string()};
}

absl::StatusOr<std::string> FindDataFile(absl::string_view relative_path) {
  std::optional<std::string> env;
  if (const char* value = std::getenv(kDataDirEnvVar); value != nullptr && *value != '\0') {
    env = value;
  }
  // The real file behind the running binary (empty if /proc is not mounted).
  std::error_code error;
  const std::string exe = std::filesystem::read_symlink("/proc/self/exe", error).string();
  std::vector<std::string> tried;
  for (const std::string& dir : DataDirCandidates(env, exe)) {
    const std::string path = (std::filesystem::path(dir) / std::string(relative_path)).string();
    if (std::filesystem::is_regular_file(path, error)) return path;
    tried.push_back(path);
  }
  if (tried.empty()) tried.push_back("(no data directory: /proc/self/exe unreadable)");
  return absl::NotFoundError(absl::StrCat(relative_path, " not found; tried ",
                                          absl::StrJoin(tried, ", "), "; set ", kDataDirEnvVar,
                                          "=DIR to look in DIR"));
}

absl::StatusOr<std::string> ResolveDataFileFlag(absl::string_view flag_value,
                                                absl::string_view flag_name,
                                                absl::string_view relative_path) {
  if (flag_value == "none") return std::string();
  if (!flag_value.empty()) return std::string(flag_value);
  absl::StatusOr<std::string> found = FindDataFile(relative_path);
  if (!found.ok()) {
    return absl::NotFoundError(absl::StrCat(flag_name, ": ", found.status().message(), ", or pass ",
                                            flag_name, "=FILE (", flag_name, "=none: no file)"));
  }
  return found;
}

}  // namespace clasp
