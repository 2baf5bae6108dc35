#pragma once
// splitmix64 (S. Vigna's public-domain generator): small, fast and fully specified, so seeded
// noise and sampling are the same on every platform (std:: distributions are not). The
// simulator's renderer and sensor model, its sensing draws and the data engine use it.

#include <cstdint>

namespace clasp {

// Advances `state` by one step and returns the next 64 random bits.
inline std::uint64_t SplitMix64Next(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9E3779B97F4A7C15ull);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

// The bits one step from state `x`: a 64-bit hash of x.
inline std::uint64_t SplitMix64(std::uint64_t x) { return SplitMix64Next(x); }

}  // namespace clasp
