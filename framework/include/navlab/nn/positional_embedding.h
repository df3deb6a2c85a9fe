// Learned positional embedding: adds a trained vector per position,
//   x[b*L + t] += P[t],  P: [max_len, d], exported as [1, max_len, d].
#ifndef NAVLAB_NN_POSITIONAL_EMBEDDING_H_
#define NAVLAB_NN_POSITIONAL_EMBEDDING_H_

#include <string>

#include "navlab/nn/tensor.h"

namespace navlab::nn {

template <typename T>
class PositionalEmbedding {
 public:
  PositionalEmbedding() = default;
  PositionalEmbedding(const std::string& name, int max_len, int d)
      : max_len_(max_len), table_(name, max_len, d, {1, max_len, d}) {}

  int max_len() const { return max_len_; }

  void Init(double std, Rng& rng) { InitNormal(table_.value, std, rng); }

  // x: [batch*length, d], length <= max_len; adds P[0..length) to each
  // sequence in place.
  void Forward(MatrixRef<T> x, int batch, int length) const {
    for (int b = 0; b < batch; ++b) {
      x.middleRows(static_cast<Eigen::Index>(b) * length, length) +=
          table_.value.topRows(length);
    }
  }

  // dP[t] += sum over sequences of dx[b*L + t]; the input gradient is dx
  // itself.
  void Backward(const ConstMatrixRef<T>& dx, int batch, int length) {
    for (int b = 0; b < batch; ++b) {
      table_.grad.topRows(length) +=
          dx.middleRows(static_cast<Eigen::Index>(b) * length, length);
    }
  }

  void CollectParameters(ParameterList<T>& out) { out.push_back(&table_); }
  Parameter<T>& table() { return table_; }

 private:
  int max_len_ = 0;
  Parameter<T> table_;
};

}  // namespace navlab::nn

#endif  // NAVLAB_NN_POSITIONAL_EMBEDDING_H_
