#include "services/common/grpc/allocator.h"

#include <malloc.h>

#include <climits>
#include <cstdlib>

namespace clasp {
namespace {

// Sets one mallopt parameter unless its environment variable already chose it.
bool Set(int param, size_t value, const char* env) {
  if (std::getenv(env) != nullptr) return true;
  const int v = value > static_cast<size_t>(INT_MAX) ? INT_MAX : static_cast<int>(value);
  return mallopt(param, v) == 1;
}

}  // namespace

bool ConfigureAllocator(const AllocatorSettings& settings) {
  bool ok = Set(M_ARENA_MAX, static_cast<size_t>(settings.arena_max), "MALLOC_ARENA_MAX");
  // A fixed mmap threshold also turns off glibc's dynamic one (which would otherwise move
  // the trim threshold with it).
  ok = Set(M_MMAP_THRESHOLD, settings.mmap_threshold_bytes, "MALLOC_MMAP_THRESHOLD_") && ok;
  ok = Set(M_TRIM_THRESHOLD, settings.trim_threshold_bytes, "MALLOC_TRIM_THRESHOLD_") && ok;
  return ok;
}

}  // namespace clasp
