// Inverted dropout with a seeded mask: in training, each element is zeroed
// with probability p and the survivors are scaled by 1/(1-p); otherwise the
// layer is the identity. The mask is kept for Backward, so a forward and its
// backward see the same draw. Every draw comes from the Rng passed in, so a
// run is reproducible from its seed.
#ifndef NAVLAB_NN_DROPOUT_H_
#define NAVLAB_NN_DROPOUT_H_

#include <cstdint>
#include <type_traits>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class Dropout {
 public:
  Dropout() = default;
  explicit Dropout(double p) : p_(p) {}

  double p() const { return p_; }

  // Applies dropout to `x` in place when `active`; remembers whether it did.
  void Forward(MatrixRef<T> x, bool active, Rng& rng) { ForwardAt(x, 0, active, rng); }

  // As Forward on a whole tensor, restricted to part of it: `x` holds the
  // elements offset .. offset + x.size() - 1 (row-major) of the tensor, and
  // gets exactly the mask values Forward would give them, from the same one
  // draw of `rng`. Acting uses it to compute only the last position.
  void ForwardAt(MatrixRef<T> x, Eigen::Index offset, bool active, Rng& rng) {
    active_ = active && p_ > 0.0;
    if (!active_) return;
    MatrixMap<T> mask = mask_.Get(x.rows(), x.cols());
    FillMask(mask.data(), offset, mask.size(), rng.Next());
    x.array() *= mask.array();
  }

  // out = base + dropout(x), one pass a row at a time (the mask row stays
  // in L1) with the same mask as Forward; out may alias base or x.
  //   ForwardCopy: out = dropout(x), x unchanged.
  void ForwardAdd(const ConstMatrixRef<T>& x, const ConstMatrixRef<T>& base, MatrixRef<T> out,
                  bool active, Rng& rng) {
    active_ = active && p_ > 0.0;
    if (!active_) {
      out = base + x;
      return;
    }
    const uint64_t key = rng.Next();
    MatrixMap<T> mask = mask_.Get(x.rows(), x.cols());
    for (Eigen::Index r = 0; r < x.rows(); ++r) {
      FillMask(mask.row(r).data(), r * x.cols(), x.cols(), key);
      out.row(r) = base.row(r) + (x.row(r).array() * mask.row(r).array()).matrix();
    }
  }

  // For a caller that draws and applies the mask piece by piece itself (the
  // attention, one score block at a time): the layer counts as active, one
  // draw from `rng` becomes *key, and the mask buffer [rows, cols] is
  // returned for FillMask(mask + i, i, count, *key), so that mask() and
  // Backward see the same mask as a Forward on the whole [rows, cols].
  MatrixMap<T> PrepareMask(Eigen::Index rows, Eigen::Index cols, Rng& rng, uint64_t* key) {
    active_ = true;
    *key = rng.Next();
    return mask_.Get(rows, cols);
  }

  // Multiplies `dx` in place by the mask of the last Forward.
  void Backward(MatrixRef<T> dx) {
    if (!active_) return;
    dx.array() *= mask_.View(dx.rows(), dx.cols()).array();
  }
  // dx = dy times the mask of the last Forward (a copy when inactive).
  void Backward(const ConstMatrixRef<T>& dy, MatrixRef<T> dx) {
    if (!active_) {
      dx = dy;
      return;
    }
    dx.array() = dy.array() * mask_.View(dy.rows(), dy.cols()).array();
  }

  // Fills mask[k], k < n, with the value of element first + k of the mask
  // keyed by `key` (one draw from the Rng): 0 with probability p, else
  // 1/(1-p). Counter-based: element i uses 16 bits of
  // Mix64(key + (i / 4) * golden), so any part of a mask can be drawn alone;
  // p is resolved to 1/65536. With AVX-512 (float), 32 elements at a time
  // from 8 hashes; the same values as the element-wise formula
  // (DropoutTest.VectorisedMaskMatchesTheFormula).
  void FillMask(T* mask, Eigen::Index first, Eigen::Index n, uint64_t key) const {
    const uint64_t threshold = static_cast<uint64_t>(p_ * 65536.0 + 0.5);
    const T scale = static_cast<T>(1.0 / (1.0 - p_));
    Eigen::Index k = 0;
#if defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512BW__)
    if constexpr (std::is_same_v<T, float>) {
      for (; k < n && ((first + k) & 3) != 0; ++k) {
        mask[k] = MaskValue(first + k, key, threshold, scale);
      }
      // the 8 hashes of 32 elements are, as little-endian 16-bit words, the
      // 32 elements' bits in order
      const __m512i golden = _mm512_set1_epi64(static_cast<long long>(kGolden));
      const __m512i m1 = _mm512_set1_epi64(static_cast<long long>(0xBF58476D1CE4E5B9ull));
      const __m512i m2 = _mm512_set1_epi64(static_cast<long long>(0x94D049BB133111EBull));
      const __m512i keys = _mm512_set1_epi64(static_cast<long long>(key));
      const __m512i thr = _mm512_set1_epi32(static_cast<int>(threshold));
      const __m512 kept = _mm512_set1_ps(scale), dropped = _mm512_setzero_ps();
      __m512i group = _mm512_add_epi64(
          _mm512_set1_epi64(static_cast<long long>((first + k) >> 2)),
          _mm512_setr_epi64(0, 1, 2, 3, 4, 5, 6, 7));
      const __m512i eight = _mm512_set1_epi64(8);
      for (; k + 32 <= n; k += 32) {
        // Mix64(key + group * golden)
        __m512i x = _mm512_add_epi64(_mm512_add_epi64(keys, _mm512_mullo_epi64(group, golden)),
                                     golden);
        x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 30)), m1);
        x = _mm512_mullo_epi64(_mm512_xor_si512(x, _mm512_srli_epi64(x, 27)), m2);
        x = _mm512_xor_si512(x, _mm512_srli_epi64(x, 31));
        const __m512i lo = _mm512_cvtepu16_epi32(_mm512_castsi512_si256(x));
        const __m512i hi = _mm512_cvtepu16_epi32(_mm512_extracti64x4_epi64(x, 1));
        _mm512_storeu_ps(mask + k,
                         _mm512_mask_blend_ps(_mm512_cmplt_epu32_mask(lo, thr), kept, dropped));
        _mm512_storeu_ps(mask + k + 16,
                         _mm512_mask_blend_ps(_mm512_cmplt_epu32_mask(hi, thr), kept, dropped));
        group = _mm512_add_epi64(group, eight);
      }
    }
#endif
    for (; k < n; ++k) mask[k] = MaskValue(first + k, key, threshold, scale);
  }

  // Element i of the mask keyed by `key`, as FillMask defines it.
  static T MaskValue(Eigen::Index i, uint64_t key, uint64_t threshold, T scale) {
    const uint64_t bits =
        Mix64(key + static_cast<uint64_t>(i >> 2) * kGolden) >> (16 * (i & 3));
    return (bits & 0xFFFFu) < threshold ? T(0) : scale;
  }

  bool active() const { return active_; }
  // The mask of the last active Forward, [rows, cols].
  MatrixMap<T> mask(Eigen::Index rows, Eigen::Index cols) {
    return mask_.View(rows, cols);
  }

 private:
  static constexpr uint64_t kGolden = 0x9E3779B97F4A7C15ull;

  double p_ = 0.0;
  bool active_ = false;
  Workspace<T> mask_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_DROPOUT_H_
