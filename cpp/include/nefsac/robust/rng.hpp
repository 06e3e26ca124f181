// The RNG of one estimate call: xoshiro256** seeded through splitmix64 from options.seed.
// Integer mapping is portable (Lemire's multiply-shift with rejection), so a seed gives the same
// samples on every platform and thread count.
#pragma once
#include <cstdint>

namespace nefsac {
class Rng {
 public:
  explicit Rng(uint64_t seed = 0) { reseed(seed); }
  void reseed(uint64_t seed) {
    uint64_t z = seed;
    for (auto& si : s_) si = splitmix(z);
  }
  uint64_t next() {
    const uint64_t result = rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0]; s_[3] ^= s_[1]; s_[1] ^= s_[2]; s_[0] ^= s_[3];
    s_[2] ^= t; s_[3] = rotl(s_[3], 45);
    return result;
  }
  // Uniform integer in [0, n), n > 0.
  uint32_t uniform(uint32_t n) {
    uint64_t x = next() >> 32;
    uint64_t m = x * uint64_t(n);
    uint32_t l = uint32_t(m);
    if (l < n) {
      const uint32_t t = uint32_t(-n) % n;
      while (l < t) { x = next() >> 32; m = x * uint64_t(n); l = uint32_t(m); }
    }
    return uint32_t(m >> 32);
  }
  // uniform(n) that also returns, in *low, the low 32 bits of the draw it used (independent of the integer,
  // which comes from the high bits): a second variate for the price of one draw (the guided sampler's coin).
  uint32_t uniform_with_low(uint32_t n, uint32_t* low) {
    uint64_t r = next();
    uint64_t m = (r >> 32) * uint64_t(n);
    uint32_t l = uint32_t(m);
    if (l < n) {
      const uint32_t t = uint32_t(-n) % n;
      while (l < t) { r = next(); m = (r >> 32) * uint64_t(n); l = uint32_t(m); }
    }
    *low = uint32_t(r);
    return uint32_t(m >> 32);
  }
  // Uniform double in [0, 1).
  double uniform01() { return double(next() >> 11) * (1.0 / 9007199254740992.0); }

 private:
  static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  static uint64_t splitmix(uint64_t& z) {
    uint64_t r = (z += 0x9e3779b97f4a7c15ULL);
    r = (r ^ (r >> 30)) * 0xbf58476d1ce4e5b9ULL;
    r = (r ^ (r >> 27)) * 0x94d049bb133111ebULL;
    return r ^ (r >> 31);
  }
  uint64_t s_[4];
};
}  // namespace nefsac
