#include "services/simulator/render/pooled_mat_allocator.h"

namespace clasp::render::internal {

PooledMatAllocator* PooledMatAllocator::Get() {
  static PooledMatAllocator* const instance = new PooledMatAllocator();
  return instance;
}

cv::UMatData* PooledMatAllocator::allocate(int dims, const int* sizes, int type, void* data,
                                           size_t* step, cv::AccessFlag /*flags*/,
                                           cv::UMatUsageFlags /*usage_flags*/) const {
  // Continuous layout: the last dimension's step is the element size.
  size_t total = CV_ELEM_SIZE(type);
  for (int i = dims - 1; i >= 0; --i) {
    if (step != nullptr) {
      if (data != nullptr && step[i] != cv::Mat::AUTO_STEP) {
        total = step[i];
      } else {
        step[i] = total;
      }
    }
    total *= static_cast<size_t>(sizes[i]);
  }
  void* block = data;
  if (block == nullptr) {
    // The most recently released block of exactly this size, if any (likely still cached).
    std::lock_guard<std::mutex> lock(mutex_);
    for (size_t i = free_blocks_.size(); i-- > 0;) {
      if (free_blocks_[i].first == total) {
        block = free_blocks_[i].second;
        pooled_bytes_ -= total;
        free_blocks_.erase(free_blocks_.begin() + static_cast<std::ptrdiff_t>(i));
        break;
      }
    }
  }
  if (block == nullptr) block = cv::fastMalloc(total);
  cv::UMatData* u = new cv::UMatData(this);
  u->data = u->origdata = static_cast<uchar*>(block);
  u->size = total;
  if (data != nullptr) u->flags |= cv::UMatData::USER_ALLOCATED;
  return u;
}

bool PooledMatAllocator::allocate(cv::UMatData* data, cv::AccessFlag /*access_flags*/,
                                  cv::UMatUsageFlags /*usage_flags*/) const {
  return data != nullptr;
}

void PooledMatAllocator::deallocate(cv::UMatData* u) const {
  if (u == nullptr) return;
  CV_Assert(u->urefcount == 0);
  CV_Assert(u->refcount == 0);
  if (!(u->flags & cv::UMatData::USER_ALLOCATED)) {
    // Keep the block; beyond the limits evict the oldest ones (least likely to be reused).
    std::vector<void*> evicted;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (u->size <= kMaxPooledBytes) {
        free_blocks_.emplace_back(u->size, u->origdata);
        pooled_bytes_ += u->size;
      } else {
        evicted.push_back(u->origdata);
      }
      size_t oldest = 0;
      while (free_blocks_.size() - oldest > kMaxPooledBlocks || pooled_bytes_ > kMaxPooledBytes) {
        pooled_bytes_ -= free_blocks_[oldest].first;
        evicted.push_back(free_blocks_[oldest].second);
        ++oldest;
      }
      free_blocks_.erase(free_blocks_.begin(),
                         free_blocks_.begin() + static_cast<std::ptrdiff_t>(oldest));
    }
    for (void* block : evicted) cv::fastFree(block);
    u->origdata = nullptr;
  }
  delete u;
}

size_t PooledMatAllocator::pooled_bytes() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return pooled_bytes_;
}

}  // namespace clasp::render::internal
