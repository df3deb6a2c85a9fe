// Finite-difference gradient checks for the nn layers and networks.
//
// A check perturbs every entry of a tensor by +-h, recomputes a scalar loss
// (central differences, in double precision) and compares with the
// analytic gradient that Backward produced. The reported error is the
// largest absolute difference divided by the largest gradient magnitude, so
// it is scale-free; layers in double precision reach ~1e-9.
#ifndef NAVLAB_TESTS_TESTING_GRADIENT_CHECK_H_
#define NAVLAB_TESTS_TESTING_GRADIENT_CHECK_H_

#include <algorithm>
#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "navlab/nn/tensor.h"
#include "navlab/random.h"

namespace navlab::test_support {

using MatrixD = nn::Matrix<double>;

// Scale-free error between an analytic gradient and central differences of
// `loss` with respect to the entries of `x` (which is perturbed in place and
// restored).
inline double GradientError(const std::function<double()>& loss, double* x,
                            Eigen::Index n, const double* analytic,
                            double h = 1e-6) {
  double max_diff = 0.0;
  double max_grad = 1e-12;
  for (Eigen::Index i = 0; i < n; ++i) {
    const double saved = x[i];
    x[i] = saved + h;
    const double up = loss();
    x[i] = saved - h;
    const double down = loss();
    x[i] = saved;
    const double numeric = (up - down) / (2.0 * h);
    max_diff = std::max(max_diff, std::abs(numeric - analytic[i]));
    max_grad = std::max({max_grad, std::abs(numeric), std::abs(analytic[i])});
  }
  return max_diff / max_grad;
}

// A random matrix with entries ~ N(0, scale^2).
inline MatrixD RandomMatrix(Eigen::Index rows, Eigen::Index cols, Rng& rng,
                            double scale = 1.0) {
  MatrixD m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = scale * rng.Normal();
  return m;
}

// sum(a * b), elementwise: the loss sum(y * r) of a fixed random r, whose
// gradient with respect to y is r.
inline double Dot(const MatrixD& a, const MatrixD& b) {
  return (a.array() * b.array()).sum();
}

// Checks every parameter of `params` against `loss`; the gradients must
// already hold the analytic values for the current parameters. Returns the
// worst error and its parameter's name in `worst`.
inline double ParameterGradientError(const nn::ParameterList<double>& params,
                                     const std::function<double()>& loss,
                                     std::string* worst = nullptr) {
  double max_error = 0.0;
  for (nn::Parameter<double>* p : params) {
    const MatrixD analytic = p->grad;
    const double e = GradientError(loss, p->value.data(), p->value.size(),
                                   analytic.data());
    if (e > max_error) {
      max_error = e;
      if (worst != nullptr) *worst = p->name;
    }
  }
  return max_error;
}

// The largest relative difference ||other - reference|| / ||reference||
// over the gradients of `params` (reference[i] and other[i] are gradients
// of params[i], e.g. from fp32 and bf16 runs); parameters whose reference
// gradient is zero are skipped. *worst_name gets the parameter's name.
template <typename M>
double WorstRelativeGradientDifference(const nn::ParameterList<float>& params,
                                       const std::vector<M>& reference,
                                       const std::vector<M>& other, std::string* worst_name) {
  double worst = 0.0;
  for (size_t i = 0; i < params.size(); ++i) {
    const double norm = reference[i].norm();
    if (norm == 0.0) continue;
    const double err = (other[i] - reference[i]).norm() / norm;
    if (err > worst) {
      worst = err;
      *worst_name = params[i]->name;
    }
  }
  return worst;
}

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_GRADIENT_CHECK_H_
