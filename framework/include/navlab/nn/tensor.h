// Building blocks shared by every layer of navlab's neural-network core.
//
// Conventions, held by every layer in this folder:
//   * Activations are row-major matrices with one row per token: a batch of
//     B sequences of length L is a [B*L, features] matrix whose row b*L + t
//     is position t of sequence b ("batch-major"). The recurrent cells also
//     take time-major activations (row t*B + b: each step a contiguous
//     block), which ToTimeMajor and ToBatchMajor convert to and from.
//   * Layers are templated on the scalar: float for training, double for the
//     finite-difference gradient checks.
//   * Forward(x, y) keeps what Backward needs inside the layer; Backward(dy)
//     *accumulates* parameter gradients (call ZeroGrad before a step) and
//     writes the gradient of the input.
//   * Weights follow PyTorch's shapes (nn.Linear weight is [out, in]) so that
//     checkpoints load into PyTorch modules unchanged.
//   * No allocation once warmed up: buffers grow to the largest size seen and
//     are then reused (Workspace).
#ifndef NAVLAB_NN_TENSOR_H_
#define NAVLAB_NN_TENSOR_H_

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <Eigen/Core>

#include "navlab/random.h"

namespace navlab::nn {

template <typename T>
using Matrix = Eigen::Matrix<T, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
template <typename T>
using Vector = Eigen::Matrix<T, 1, Eigen::Dynamic, Eigen::RowMajor>;
// Views: a whole matrix, a Workspace block, or contiguous top rows of either.
template <typename T>
using MatrixRef = Eigen::Ref<Matrix<T>>;
template <typename T>
using ConstMatrixRef = Eigen::Ref<const Matrix<T>>;
template <typename T>
using MatrixMap = Eigen::Map<Matrix<T>, Eigen::AlignedMax>;
// A view with a row stride (e.g. one head's columns of a fused QKV matrix).
template <typename T>
using StridedMap = Eigen::Map<Matrix<T>, 0, Eigen::OuterStride<>>;
template <typename T>
using ConstStridedMap = Eigen::Map<const Matrix<T>, 0, Eigen::OuterStride<>>;

// Rows of B sequences of L steps: batch-major (row b*L + t) to time-major
// (row t*B + b), and back. `out` must not alias `in`.
template <typename In, typename Out>
void ToTimeMajor(const In& in, Eigen::Index B, Eigen::Index L, Out&& out) {
  for (Eigen::Index b = 0; b < B; ++b) {
    for (Eigen::Index t = 0; t < L; ++t) out.row(t * B + b) = in.row(b * L + t);
  }
}
template <typename In, typename Out>
void ToBatchMajor(const In& in, Eigen::Index B, Eigen::Index L, Out&& out) {
  for (Eigen::Index b = 0; b < B; ++b) {
    for (Eigen::Index t = 0; t < L; ++t) out.row(b * L + t) = in.row(t * B + b);
  }
}

// A growable scratch buffer handing out matrix views. Get() reallocates only
// when asked for more elements than ever before, so a layer that sees a
// training batch first and acting batches later never allocates again.
// Views are invalidated by a Get() that grows the buffer.
template <typename T>
class Workspace {
 public:
  MatrixMap<T> Get(Eigen::Index rows, Eigen::Index cols) {
    const Eigen::Index n = rows * cols;
    if (n > static_cast<Eigen::Index>(data_.size())) {
      data_.resize(static_cast<size_t>(n));
    }
    return MatrixMap<T>(data_.data(), rows, cols);
  }
  // The view returned by the last Get with the same shape (no growth).
  MatrixMap<T> View(Eigen::Index rows, Eigen::Index cols) {
    return MatrixMap<T>(data_.data(), rows, cols);
  }

 private:
  std::vector<T, Eigen::aligned_allocator<T>> data_;
};

// A trainable tensor: its value, the gradient accumulated by Backward, and
// its name and shape in checkpoints. The value is stored as a 2-D matrix
// (rows x cols); `shape` is how it is exported (e.g. [1, L, d] for the
// positional embedding, [out] for a bias).
template <typename T>
struct Parameter {
  std::string name;
  std::vector<int64_t> shape;
  Matrix<T> value;
  Matrix<T> grad;

  Parameter() = default;
  Parameter(std::string n, Eigen::Index rows, Eigen::Index cols,
            std::vector<int64_t> export_shape)
      : name(std::move(n)),
        shape(std::move(export_shape)),
        value(Matrix<T>::Zero(rows, cols)),
        grad(Matrix<T>::Zero(rows, cols)) {}

  Eigen::Index size() const { return value.size(); }
};

template <typename T>
using ParameterList = std::vector<Parameter<T>*>;

template <typename T>
void ZeroGrad(const ParameterList<T>& params) {
  for (Parameter<T>* p : params) p->grad.setZero();
}

// Fills `m` with N(0, std^2) draws (the paper code's initialisation of
// linear and embedding weights: std 0.02).
template <typename T>
void InitNormal(Matrix<T>& m, double std, Rng& rng) {
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    m.data()[i] = static_cast<T>(std * rng.Normal());
  }
}

// Fills `m` with U(-bound, bound) draws (PyTorch's default for recurrent
// cells: bound = 1/sqrt(hidden)).
template <typename T>
void InitUniform(Matrix<T>& m, double bound, Rng& rng) {
  for (Eigen::Index i = 0; i < m.size(); ++i) {
    m.data()[i] = static_cast<T>(rng.Uniform(-bound, bound));
  }
}

// Copies values between two parameter lists of the same layout (the target
// network update).
template <typename T>
void CopyValues(const ParameterList<T>& from, const ParameterList<T>& to) {
  for (size_t i = 0; i < from.size(); ++i) to[i]->value = from[i]->value;
}

}  // namespace navlab::nn

#endif  // NAVLAB_NN_TENSOR_H_
