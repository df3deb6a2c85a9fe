// Gradient checks and behaviour tests of the recurrent cells (navlab/nn/gru.h,
// navlab/nn/lstm.h); split from nn_test.cc so that the build runs the three
// nn test units side by side.
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "navlab/nn/gru.h"
#include "navlab/nn/lstm.h"
#include "navlab/nn/tensor.h"
#include "testing/gradient_check.h"

namespace navlab::nn {
namespace {

using test_support::Dot;
using test_support::GradientError;
using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

constexpr double kTolerance = 1e-6;


template <typename Cell>
void CheckRecurrent(Cell& cell, bool with_state, int length = 4) {
  SCOPED_TRACE(::testing::Message() << (with_state ? "with state" : "zero state")
                                    << ", length " << length);
  Rng rng(14);
  cell.Init(rng);
  const int batch = 3, in = 5, hidden = cell.hidden();
  MatrixD x = RandomMatrix(batch * length, in, rng);
  MatrixD r = RandomMatrix(batch * length, hidden, rng);
  MatrixD state = RandomMatrix(batch, cell.state_size(), rng);
  MatrixD y(batch * length, hidden), dx(batch * length, in);
  auto loss = [&] {
    cell.Forward(x, batch, length, with_state ? state.data() : nullptr, y);
    return Dot(y, r);
  };
  ParameterList<double> params;
  cell.CollectParameters(params);
  ZeroGrad(params);
  loss();
  cell.Backward(r, dx);
  EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
  std::string worst;
  EXPECT_LT(ParameterGradientError(params, loss, &worst), kTolerance) << worst;
}

TEST(GruTest, GradientsMatchFiniteDifferences) {
  Gru<double> gru("gru", 5, 6);
  CheckRecurrent(gru, false);
  CheckRecurrent(gru, true);
  CheckRecurrent(gru, false, 1);  // one step: W_hh gets a gradient only from the state
  CheckRecurrent(gru, true, 1);
}

TEST(LstmTest, GradientsMatchFiniteDifferences) {
  Lstm<double> lstm("lstm", 5, 6);
  CheckRecurrent(lstm, false);
  CheckRecurrent(lstm, true);
  CheckRecurrent(lstm, false, 1);
  CheckRecurrent(lstm, true, 1);
}

// The sequences of a batch are independent: rows b*L .. b*L + L-1 of the
// batch's output and input gradient are what sequence b gives alone, from
// its own initial state. The gradient checks cannot see a layout error that
// Forward and Backward share; this can (the cells order steps time-major
// inside and batch-major outside).
// A cell initialised from `seed`, with 3 sequences of 4 steps of 5 inputs:
// x, an output gradient dy and an initial state per sequence.
struct RecurrentCase {
  static constexpr int batch = 3, length = 4, in = 5;
  int hidden;
  MatrixD x, dy, state;
};
template <typename Cell>
RecurrentCase MakeRecurrentCase(Cell& cell, uint64_t seed) {
  Rng rng(seed);
  cell.Init(rng);
  using C = RecurrentCase;
  const int hidden = cell.hidden();
  MatrixD x = RandomMatrix(C::batch * C::length, C::in, rng);
  MatrixD dy = RandomMatrix(C::batch * C::length, hidden, rng);
  MatrixD state = RandomMatrix(C::batch, cell.state_size(), rng);
  return {hidden, std::move(x), std::move(dy), std::move(state)};
}

template <typename Cell>
void CheckBatchRowsIndependent(Cell& cell) {
  const RecurrentCase c = MakeRecurrentCase(cell, 18);
  const int batch = c.batch, length = c.length, in = c.in, hidden = c.hidden;
  const MatrixD& x = c.x;
  const MatrixD& dy = c.dy;
  const MatrixD& state = c.state;
  for (const bool with_state : {false, true}) {
    SCOPED_TRACE(with_state ? "with state" : "zero state");
    MatrixD y(batch * length, hidden), dx(batch * length, in);
    cell.Forward(x, batch, length, with_state ? state.data() : nullptr, y);
    cell.Backward(dy, dx);
    for (int b = 0; b < batch; ++b) {
      const MatrixD xb = x.middleRows(b * length, length);
      const MatrixD dyb = dy.middleRows(b * length, length);
      const MatrixD sb = state.row(b);
      MatrixD yb(length, hidden), dxb(length, in);
      cell.Forward(xb, 1, length, with_state ? sb.data() : nullptr, yb);
      cell.Backward(dyb, dxb);
      EXPECT_LT((y.middleRows(b * length, length) - yb).cwiseAbs().maxCoeff(), 1e-12) << b;
      EXPECT_LT((dx.middleRows(b * length, length) - dxb).cwiseAbs().maxCoeff(), 1e-12) << b;
    }
  }
}

TEST(GruTest, BatchRowsAreIndependent) {
  Gru<double> gru("gru", 5, 6);
  CheckBatchRowsIndependent(gru);
}

TEST(LstmTest, BatchRowsAreIndependent) {
  Lstm<double> lstm("lstm", 5, 6);
  CheckBatchRowsIndependent(lstm);
}

// The time-major interface (what the DRQN uses) computes what the
// batch-major one does, on the same rows reordered: outputs, input
// gradients and parameter gradients.
template <typename Cell>
void CheckTimeMajorMatchesBatchMajor(Cell& cell) {
  const RecurrentCase c = MakeRecurrentCase(cell, 19);
  const int batch = c.batch, length = c.length, in = c.in, hidden = c.hidden;
  const MatrixD& x = c.x;
  const MatrixD& dy = c.dy;
  const MatrixD& state = c.state;
  ParameterList<double> params;
  cell.CollectParameters(params);
  for (const bool with_state : {false, true}) {
    SCOPED_TRACE(with_state ? "with state" : "zero state");
    const double* s0 = with_state ? state.data() : nullptr;
    MatrixD y(batch * length, hidden), dx(batch * length, in);
    ZeroGrad(params);
    cell.Forward(x, batch, length, s0, y);
    cell.Backward(dy, dx);
    std::vector<MatrixD> grads;
    for (const Parameter<double>* p : params) grads.push_back(p->grad);

    MatrixD xt(batch * length, in), dyt(batch * length, hidden);
    ToTimeMajor(x, batch, length, xt);
    ToTimeMajor(dy, batch, length, dyt);
    MatrixD yt(batch * length, hidden), dxt(batch * length, in);
    ZeroGrad(params);
    cell.ForwardTimeMajor(xt, batch, length, s0, yt);
    cell.BackwardTimeMajor(xt, yt, dyt, dxt);
    MatrixD y2(batch * length, hidden), dx2(batch * length, in);
    ToBatchMajor(yt, batch, length, y2);
    ToBatchMajor(dxt, batch, length, dx2);
    EXPECT_LT((y2 - y).cwiseAbs().maxCoeff(), 1e-12);
    EXPECT_LT((dx2 - dx).cwiseAbs().maxCoeff(), 1e-12);
    for (size_t i = 0; i < params.size(); ++i) {
      EXPECT_LT((params[i]->grad - grads[i]).cwiseAbs().maxCoeff(), 1e-12) << params[i]->name;
    }
    // and the reordering is not the identity here
    EXPECT_GT((xt - x).cwiseAbs().maxCoeff(), 0.0);
  }
}

TEST(GruTest, TimeMajorMatchesBatchMajor) {
  Gru<double> gru("gru", 5, 6);
  CheckTimeMajorMatchesBatchMajor(gru);
}

TEST(LstmTest, TimeMajorMatchesBatchMajor) {
  Lstm<double> lstm("lstm", 5, 6);
  CheckTimeMajorMatchesBatchMajor(lstm);
}

// Acting carries the state one step at a time; it must give what one pass
// over the whole sequence gives, up to float rounding (a one-row product and
// a many-row product sum in different orders).
TEST(GruTest, StepByStepEqualsWholeSequence) {
  Rng rng(15);
  Gru<float> gru("gru", 3, 4);
  gru.Init(rng);
  const int length = 6;
  Matrix<float> x(length, 3);
  for (int i = 0; i < x.size(); ++i) x.data()[i] = static_cast<float>(rng.Normal());
  Matrix<float> y(length, 4), step_y(1, 4);
  gru.Forward(x, 1, length, nullptr, y);
  Matrix<float> state = Matrix<float>::Zero(1, 4);
  for (int t = 0; t < length; ++t) {
    gru.Forward(x.row(t), 1, 1, state.data(), step_y);
    state = gru.final_state();
    EXPECT_LT((step_y.row(0) - y.row(t)).cwiseAbs().maxCoeff(), 1e-6f) << "step " << t;
  }
}

TEST(LstmTest, StepByStepEqualsWholeSequence) {
  Rng rng(16);
  Lstm<float> lstm("lstm", 3, 4);
  lstm.Init(rng);
  const int length = 6;
  Matrix<float> x(length, 3);
  for (int i = 0; i < x.size(); ++i) x.data()[i] = static_cast<float>(rng.Normal());
  Matrix<float> y(length, 4), step_y(1, 4);
  lstm.Forward(x, 1, length, nullptr, y);
  Matrix<float> state = Matrix<float>::Zero(1, 8);
  for (int t = 0; t < length; ++t) {
    lstm.Forward(x.row(t), 1, 1, state.data(), step_y);
    lstm.FinalState(state.data());
    EXPECT_LT((step_y.row(0) - y.row(t)).cwiseAbs().maxCoeff(), 1e-6f) << "step " << t;
  }
}

}  // namespace
}  // namespace navlab::nn
