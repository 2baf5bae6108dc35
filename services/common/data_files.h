#pragma once
// Where CLASP's read-only data (the perception classifier model) is found at run time, so
// that an installed or copied tree works without the source tree it was built from.
//
// Lookup: $CLASP_DATA_DIR when it is set (an explicit override, not second-guessed: a wrong
// value fails rather than silently falling back), otherwise <binary's dir>/../share/clasp,
// the layout of `cmake --install` (PREFIX/bin, PREFIX/share/clasp) and of the build tree
// (BUILD/bin, BUILD/share/clasp, staged at configure time). The binary's dir comes from
// /proc/self/exe, so a symlink to the binary still finds the data next to the real file.

#include <optional>
#include <string>
#include <vector>
#include "absl/strings/string_view.h"

#include "absl/status/statusor.h"

namespace clasp {

// The environment variable that replaces the data directory next to the binary.
inline constexpr char kDataDirEnvVar[] = "CLASP_DATA_DIR";

// The data directories to try, in order, given the value of $CLASP_DATA_DIR (nullopt when
// unset or empty) and the absolute path of the running binary. Pure: no file-system access.
std::vector<std::string> DataDirCandidates(const std::optional<std::string>& data_dir_env,
                                           const std::string& exe_path);

// The path of `relative_path` (e.g. "perception/classifier.yml.gz") in the first candidate
// data directory of this process that holds it. NOT_FOUND naming every path tried, and the
// override to use, when none does.
absl::StatusOr<std::string> FindDataFile(absl::string_view relative_path);

// The file a data-file flag names: the flag's value when it is a path, "" (no file) when it
// is "none", and FindDataFile(relative_path) when it is empty (the default). Errors name
// `flag_name`.
absl::StatusOr<std::string> ResolveDataFileFlag(absl::string_view flag_value,
                                                absl::string_view flag_name,
                                                absl::string_view relative_path);

}  // namespace clasp
