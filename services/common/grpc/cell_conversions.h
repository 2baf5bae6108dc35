#pragma once
// The cell model (services/common/cell/cell.h) on the wire and in robot files.

#include <string>

#include "absl/status/statusor.h"
#include "clasp/v1/cell.pb.h"
#include "services/common/cell/cell.h"

namespace clasp {

v1::Cell ToProtoCell(const cell::Cell& cell);

// A cell from its message: every field is taken as given (proto3 has no "unset" for plain
// numbers, so a message must carry the whole cell), then ValidateCell. INVALID_ARGUMENT
// naming `field` and the offending part for an arm other than "wx250s", a bad zone or a cell
// ValidateCell refuses.
absl::StatusOr<cell::Cell> FromProtoCell(const v1::Cell& message, const std::string& field);

}  // namespace clasp
