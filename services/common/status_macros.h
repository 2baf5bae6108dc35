#pragma once
// RETURN_IF_ERROR / ASSIGN_OR_RETURN: absl 20220623 ships no status macros, so they live
// here once for the whole project.

#include "absl/status/status.h"
#include "absl/status/statusor.h"

#define CLASP_STATUS_CONCAT_INNER(a, b) a##b
#define CLASP_STATUS_CONCAT(a, b) CLASP_STATUS_CONCAT_INNER(a, b)

// Evaluates `expr` (an absl::Status); returns it from the enclosing function if not OK.
#define RETURN_IF_ERROR(expr)                         \
  do {                                                \
    ::absl::Status clasp_status_ = (expr);            \
    if (!clasp_status_.ok()) return clasp_status_;    \
  } while (false)

// ASSIGN_OR_RETURN(lhs, expr): evaluates `expr` (an absl::StatusOr<T>); on error returns the
// status, otherwise moves the value into `lhs` (which may be a declaration).
#define ASSIGN_OR_RETURN(lhs, expr) \
  CLASP_ASSIGN_OR_RETURN_IMPL(CLASP_STATUS_CONCAT(clasp_statusor_, __LINE__), lhs, expr)
#define CLASP_ASSIGN_OR_RETURN_IMPL(statusor, lhs, expr) \
  auto statusor = (expr);                                \
  if (!statusor.ok()) return std::move(statusor).status(); \
  lhs = std::move(statusor).value()
