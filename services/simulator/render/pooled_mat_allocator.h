#pragma once
// A cv::MatAllocator that keeps released image buffers for reuse. Fresh multi-megabyte
// buffers cost a page fault per 4 KiB on first write (most of a 512×512 render's time on a
// VM); recycling released ones keeps them resident. Internal to clasp_render.

#include <cstddef>
#include <mutex>
#include <utility>
#include <vector>

#include "opencv2/core.hpp"

namespace clasp::render::internal {

class PooledMatAllocator final : public cv::MatAllocator {
 public:
  // At most this many bytes and blocks are kept; beyond that the oldest released blocks are
  // freed.
  static constexpr size_t kMaxPooledBytes = size_t{64} << 20;
  static constexpr size_t kMaxPooledBlocks = 32;

  // The process-wide instance (never destroyed, so Mats may outlive static destruction).
  static PooledMatAllocator* Get();

  cv::UMatData* allocate(int dims, const int* sizes, int type, void* data, size_t* step,
                         cv::AccessFlag flags, cv::UMatUsageFlags usage_flags) const override;
  bool allocate(cv::UMatData* data, cv::AccessFlag access_flags,
                cv::UMatUsageFlags usage_flags) const override;
  void deallocate(cv::UMatData* data) const override;

  // Bytes currently held for reuse (for tests).
  size_t pooled_bytes() const;

 private:
  mutable std::mutex mutex_;
  mutable std::vector<std::pair<size_t, void*>> free_blocks_;  // (size in bytes, block)
  mutable size_t pooled_bytes_ = 0;
};

}  // namespace clasp::render::internal
