#pragma once
// Process-wide glibc malloc settings every CLASP binary starts with (InitBinary calls
// ConfigureAllocator). Frames are multi-megabyte buffers allocated and freed at the control
// rate; glibc's defaults serve each one from a fresh mmap (or return the heap top to the
// kernel after every free), so every 4 KiB page of every frame is faulted in again. See
// docs/PERFORMANCE.md for the measurements behind the values.

#include <cstddef>

namespace clasp {

struct AllocatorSettings {
  // Allocations at least this large come from mmap (and go back to the kernel on free).
  // 32 MiB is glibc's largest accepted value on 64-bit; frames (<= 4 MiB at 1024²) stay on
  // the heap and are reused without page faults.
  size_t mmap_threshold_bytes = size_t{32} << 20;
  // Free memory at the top of a heap is returned to the kernel only beyond this much.
  size_t trim_threshold_bytes = size_t{64} << 20;
  // Malloc arenas, not glibc's 8 per core: freed frame buffers otherwise stay held in
  // per-thread arenas (the coordinator soak's RSS grew 321 -> 445 MB with the default).
  int arena_max = 2;
};

// Applies `settings` with mallopt. A setting whose glibc environment variable is set
// (MALLOC_MMAP_THRESHOLD_, MALLOC_TRIM_THRESHOLD_, MALLOC_ARENA_MAX) is left to it, so an
// operator can override each one. Returns false if glibc rejected a value.
bool ConfigureAllocator(const AllocatorSettings& settings = {});

}  // namespace clasp
