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
  void Forward(MatrixRef<T> x, bool active, Rng& rng) {
    active_ = active && p_ > 0.0;
    if (!active_) return;
    MatrixMap<T> mask = mask_.Get(x.rows(), x.cols());
    FillMask(mask.data(), mask.size(), rng);
    x.array() *= mask.array();
  }

  // Multiplies `dx` in place by the mask of the last Forward.
  void Backward(MatrixRef<T> dx) {
    if (!active_) return;
    dx.array() *= mask_.View(dx.rows(), dx.cols()).array();
  }

  // Fills `n` mask values: 0 with probability p, else 1/(1-p). One draw
  // from `rng` keys a counter-based stream: element i uses 16 bits of
  // Mix64(key + (i / 4) * golden), so the loop vectorises; p is resolved to
  // 1/65536.
  void FillMask(T* mask, Eigen::Index n, Rng& rng) const {
    const uint64_t threshold = static_cast<uint64_t>(p_ * 65536.0 + 0.5);
    const T scale = static_cast<T>(1.0 / (1.0 - p_));
    const uint64_t key = rng.Next();
    for (Eigen::Index i = 0; i < n; ++i) {
      const uint64_t bits =
          Mix64(key + static_cast<uint64_t>(i >> 2) * 0x9E3779B97F4A7C15ull) >> (16 * (i & 3));
      mask[i] = (bits & 0xFFFFu) < threshold ? T(0) : scale;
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
