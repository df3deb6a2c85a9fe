// Adam (Kingma & Ba), with PyTorch's update and defaults:
//   m = b1 m + (1 - b1) g,  v = b2 v + (1 - b2) g^2
//   p -= lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
// and optional clipping of the global gradient norm before the step, as
// torch.nn.utils.clip_grad_norm_ (scale by max_norm / (norm + 1e-6) when the
// norm exceeds max_norm).
#ifndef NAVLAB_NN_ADAM_H_
#define NAVLAB_NN_ADAM_H_

#include <cmath>
#include <vector>

#include "navlab/nn/tensor.h"

namespace navlab::nn {

struct AdamOptions {
  double lr = 1e-4;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  double max_grad_norm = 0.0;  // 0: no clipping
};

template <typename T>
class Adam {
 public:
  Adam(ParameterList<T> params, AdamOptions options)
      : params_(std::move(params)), options_(options) {
    for (Parameter<T>* p : params_) {
      m_.push_back(Matrix<T>::Zero(p->value.rows(), p->value.cols()));
      v_.push_back(Matrix<T>::Zero(p->value.rows(), p->value.cols()));
    }
  }

  const AdamOptions& options() const { return options_; }
  // A new learning rate for the following steps; the moments and the step
  // count carry on.
  void set_lr(double lr) { options_.lr = lr; }
  long steps() const { return t_; }

  // The whole state, for saving a trial (navlab/state.h): the first and
  // second moment estimates of parameter k (the shape of its value) and the
  // step count.
  Matrix<T>& first_moment(size_t k) { return m_[k]; }
  Matrix<T>& second_moment(size_t k) { return v_[k]; }
  const Matrix<T>& first_moment(size_t k) const { return m_[k]; }
  const Matrix<T>& second_moment(size_t k) const { return v_[k]; }
  void set_steps(long t) { t_ = t; }

  // The global L2 norm of the gradients.
  double GradNorm() const {
    double sum = 0.0;
    for (const Parameter<T>* p : params_) {
      sum += static_cast<double>(p->grad.squaredNorm());
    }
    return std::sqrt(sum);
  }

  // Clips (if enabled) and applies one update; returns the gradient norm
  // before clipping (0 if clipping is off and it was not computed).
  double Step() {
    double norm = 0.0;
    if (options_.max_grad_norm > 0.0) {
      norm = GradNorm();
      if (norm > options_.max_grad_norm) {
        const T s = static_cast<T>(options_.max_grad_norm / (norm + 1e-6));
        for (Parameter<T>* p : params_) p->grad *= s;
      }
    }
    ++t_;
    const T b1 = static_cast<T>(options_.beta1);
    const T b2 = static_cast<T>(options_.beta2);
    const T c1 = static_cast<T>(1.0 - std::pow(options_.beta1, static_cast<double>(t_)));
    const T c2 = static_cast<T>(1.0 - std::pow(options_.beta2, static_cast<double>(t_)));
    const T lr = static_cast<T>(options_.lr);
    const T eps = static_cast<T>(options_.eps);
    const T inv_sqrt_c2 = T(1) / std::sqrt(c2);
    for (size_t k = 0; k < params_.size(); ++k) {
      T* w = params_[k]->value.data();
      const T* g = params_[k]->grad.data();
      T* m = m_[k].data();
      T* v = v_[k].data();
      const Eigen::Index n = params_[k]->value.size();
      for (Eigen::Index i = 0; i < n; ++i) {
        m[i] = b1 * m[i] + (T(1) - b1) * g[i];
        v[i] = b2 * v[i] + (T(1) - b2) * g[i] * g[i];
        // PyTorch: denom = sqrt(v) / sqrt(c2) + eps; step = lr / c1
        w[i] -= (lr / c1) * m[i] / (std::sqrt(v[i]) * inv_sqrt_c2 + eps);
      }
    }
    return norm;
  }

 private:
  ParameterList<T> params_;
  AdamOptions options_;
  std::vector<Matrix<T>> m_, v_;
  long t_ = 0;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_ADAM_H_
