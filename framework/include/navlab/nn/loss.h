// Regression losses on TD errors, element-wise with per-element weights.
//
//   MSE:   l(e) = e^2                          dl/de = 2e
//   Huber: l(e) = e^2 / 2 for |e| <= delta,    dl/de = e
//                 delta (|e| - delta / 2)      dl/de = delta sign(e)
// (PyTorch's HuberLoss; with delta 1 also smooth_l1.) MSE here is the plain
// square, so a "sum" reduction is the paper code's sum of squared errors.
#ifndef NAVLAB_NN_LOSS_H_
#define NAVLAB_NN_LOSS_H_

#include <cmath>

namespace navlab::nn {

enum class LossKind { kMse, kHuber };

// The loss of one error and its derivative.
template <typename T>
struct LossValue {
  T loss;
  T grad;
};

template <typename T>
LossValue<T> ElementLoss(LossKind kind, T error, T delta = T(1)) {
  if (kind == LossKind::kMse) return {error * error, T(2) * error};
  const T a = std::abs(error);
  if (a <= delta) return {T(0.5) * error * error, error};
  return {delta * (a - T(0.5) * delta), error > T(0) ? delta : -delta};
}

// Weighted sum: loss = sum_i w_i l(e_i); writes d loss / d e_i into grad.
template <typename T>
T WeightedLoss(LossKind kind, const T* error, const T* weight, int n, T* grad,
               T delta = T(1)) {
  T total = T(0);
  for (int i = 0; i < n; ++i) {
    const LossValue<T> v = ElementLoss(kind, error[i], delta);
    total += weight[i] * v.loss;
    grad[i] = weight[i] * v.grad;
  }
  return total;
}

}  // namespace navlab::nn

#endif  // NAVLAB_NN_LOSS_H_
