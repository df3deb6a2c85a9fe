// Inverted dropout with a seeded mask: in training, each element is zeroed
// with probability p and the survivors are scaled by 1/(1-p); otherwise the
// layer is the identity. The mask is kept for Backward, so a forward and its
// backward see the same draw. Every draw comes from the Rng passed in, so a
// run is reproducible from its seed.
#ifndef NAVLAB_NN_DROPOUT_H_
#define NAVLAB_NN_DROPOUT_H_

#include <cstdint>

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
  // Mix64(key + (i / 4) * golden), so the loop vectorises and any part of a
  // mask can be drawn alone; p is resolved to 1/65536.
  void FillMask(T* mask, Eigen::Index first, Eigen::Index n, uint64_t key) const {
    const uint64_t threshold = static_cast<uint64_t>(p_ * 65536.0 + 0.5);
    const T scale = static_cast<T>(1.0 / (1.0 - p_));
    for (Eigen::Index k = 0; k < n; ++k) {
      const Eigen::Index i = first + k;
      const uint64_t bits =
          Mix64(key + static_cast<uint64_t>(i >> 2) * 0x9E3779B97F4A7C15ull) >> (16 * (i & 3));
      mask[k] = (bits & 0xFFFFu) < threshold ? T(0) : scale;
    }
  }

  bool active() const { return active_; }
  // The mask of the last active Forward, [rows, cols].
  MatrixMap<T> mask(Eigen::Index rows, Eigen::Index cols) {
    return mask_.View(rows, cols);
  }

 private:
  double p_ = 0.0;
  bool active_ = false;
  Workspace<T> mask_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_DROPOUT_H_
