// Seeded random streams.
//
// Every trial has one seed. Each component draws from its own stream, derived
// from the trial seed and a fixed name, so that adding a component (or a draw
// in one component) never shifts the numbers another component sees:
//
//   trial seed s
//     DeriveSeed(s, "env")            platform position and other per-trial draws
//     DeriveSeed(s, "env.episode", k) the start pose of episode k (Reset seed)
//     DeriveSeed(s, "agent")          network initialisation, replay sampling
//     DeriveSeed(s, "exploration")    epsilon-greedy and other acting noise
//
// The generator and the distributions are implemented here, not taken from
// <random>, whose distributions differ between standard libraries: a seed gives
// the same numbers on every build.
#ifndef NAVLAB_RANDOM_H_
#define NAVLAB_RANDOM_H_

#include <array>
#include <cmath>
#include <cstdint>
#include <string_view>

#include "navlab/export.h"

namespace navlab {

// SplitMix64 finaliser: a bijective 64-bit mix.
constexpr uint64_t Mix64(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

// FNV-1a hash of a stream name, or of any bytes: continuing from `h` hashes
// data that comes in parts (HashName(b, HashName(a)) == HashName(a + b)).
inline constexpr uint64_t kFnvOffsetBasis = 0xCBF29CE484222325ull;
constexpr uint64_t HashName(std::string_view name, uint64_t h = kFnvOffsetBasis) {
  for (char c : name) {
    h ^= static_cast<unsigned char>(c);
    h *= 0x100000001B3ull;
  }
  return h;
}

// The seed of stream `name` (and optional index, e.g. an episode number) of
// the trial with seed `seed`.
constexpr uint64_t DeriveSeed(uint64_t seed, std::string_view name,
                              uint64_t index = 0) {
  return Mix64(Mix64(seed ^ HashName(name)) + Mix64(index + 1));
}

// xoshiro256** (Blackman & Vigna): fast, 256-bit state, passes BigCrush.
class Rng {
  // __extension__: 128-bit integers are a GCC/Clang extension; -Wpedantic
  // would flag them otherwise.
  __extension__ typedef unsigned __int128 Uint128;

 public:
  explicit Rng(uint64_t seed = 0) { Seed(seed); }

  void Seed(uint64_t seed) {
    uint64_t x = seed;
    for (auto& s : s_) {
      x = Mix64(x);
      s = x;
    }
  }

  uint64_t Next() {
    const uint64_t result = Rotl(s_[1] * 5, 7) * 9;
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }

  // Advances the state by n numbers, as n calls of Next().
  void Discard(uint64_t n) {
    for (uint64_t i = 0; i < n; ++i) Next();
  }
  // The generator's whole state, for saving a trial (navlab/state.h).
  using State = std::array<uint64_t, 4>;
  State state() const { return {s_[0], s_[1], s_[2], s_[3]}; }
  void set_state(const State& state) {
    for (int i = 0; i < 4; ++i) s_[i] = state[static_cast<size_t>(i)];
  }

  bool operator==(const Rng& other) const {
    return s_[0] == other.s_[0] && s_[1] == other.s_[1] && s_[2] == other.s_[2] &&
           s_[3] == other.s_[3];
  }

  // Uniform in [0, 1) with 53 random bits.
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  // Uniform in [lo, hi).
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform in [0, 1) as float, 24 random bits.
  float UniformFloat() { return static_cast<float>(Next() >> 40) * 0x1.0p-24f; }
  // Uniform integer in [0, n), n > 0, without modulo bias (Lemire's method).
  uint64_t UniformInt(uint64_t n) {
    Uint128 m = static_cast<Uint128>(Next()) * n;
    uint64_t low = static_cast<uint64_t>(m);
    if (low < n) {
      const uint64_t threshold = -n % n;
      while (low < threshold) {
        m = static_cast<Uint128>(Next()) * n;
        low = static_cast<uint64_t>(m);
      }
    }
    return static_cast<uint64_t>(m >> 64);
  }
  // True with probability p.
  bool Bernoulli(double p) { return Uniform() < p; }
  // Standard normal (Box-Muller; the second value is discarded for
  // simplicity, so each call consumes exactly two draws).
  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }
  double Normal(double mean, double stddev) { return mean + stddev * Normal(); }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t s_[4];
};

}  // namespace navlab

#endif  // NAVLAB_RANDOM_H_
