// Gradient checks and behaviour tests of the causal self-attention layer
// (navlab/nn/attention.h); split from nn_test.cc so that the build runs the
// three nn test units side by side.
#include <cmath>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "navlab/nn/attention.h"
#include "testing/gradient_check.h"

namespace navlab::nn {
namespace {

using test_support::Dot;
using test_support::GradientError;
using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

constexpr double kTolerance = 1e-6;


struct AttentionCase {
  double dropout;
  int batch, length, d, heads;
};

class AttentionTest : public ::testing::TestWithParam<AttentionCase> {};

// Head width 4 runs the kernels' any-width path; 16 (two double packets on
// AVX-512) their packet path, at lengths that are not a whole number of
// packets. Combine's rows run on CombineStrips at lengths 11 and 19 (score
// rows of 16 and 24) and on its general loop at 5 (fewer than kRows rows)
// and 70 (rows of 72, longer than the strips' widths).
TEST_P(AttentionTest, GradientsMatchFiniteDifferences) {
  const AttentionCase c = GetParam();
  const double p = c.dropout;
  Rng rng(10);
  const int batch = c.batch, length = c.length, d = c.d, heads = c.heads;
  CausalSelfAttention<double> attn("attn", d, heads, /*qkv_bias=*/true, p);
  attn.Init(0.5, rng);
  MatrixD x = RandomMatrix(batch * length, d, rng), r = RandomMatrix(batch * length, d, rng);
  MatrixD y(batch * length, d), dx(batch * length, d);
  auto loss = [&] {
    Rng fixed(11);
    attn.Forward(x, batch, length, p > 0, fixed, y);
    return Dot(y, r);
  };
  ParameterList<double> params;
  attn.CollectParameters(params);
  ZeroGrad(params);
  loss();
  attn.Backward(r, dx);
  EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
  std::string worst;
  EXPECT_LT(ParameterGradientError(params, loss, &worst), kTolerance) << worst;
}

INSTANTIATE_TEST_SUITE_P(Shapes, AttentionTest,
                         ::testing::Values(AttentionCase{0.0, 2, 5, 8, 2},
                                           AttentionCase{0.4, 2, 5, 8, 2},
                                           AttentionCase{0.0, 2, 11, 32, 2},
                                           AttentionCase{0.4, 1, 19, 32, 2},
                                           AttentionCase{0.0, 1, 70, 32, 2}));

// The float layer (packet kernels, the active GEMM backend) against a dense
// double reference written from the definition, at the paper's sizes.
TEST(AttentionTest, FloatMatchesADenseDoubleReference) {
  Rng rng(21);
  const int batch = 3, length = 45, d = 128, heads = 8, dh = d / heads;
  CausalSelfAttention<float> attn("attn", d, heads, false, 0.0);
  attn.Init(0.1, rng);
  const MatrixD xd = RandomMatrix(batch * length, d, rng);
  const Matrix<float> x = xd.cast<float>();
  Matrix<float> y(batch * length, d);
  attn.Forward(x, batch, length, false, rng, y);

  const MatrixD wqkv = attn.qkv().weight().value.cast<double>();
  const MatrixD wproj = attn.proj().weight().value.cast<double>();
  const MatrixD bproj = attn.proj().bias().value.cast<double>();
  const MatrixD qkv = xd * wqkv.transpose();
  MatrixD ctx(batch * length, d);
  for (int b = 0; b < batch; ++b) {
    for (int h = 0; h < heads; ++h) {
      const MatrixD q = qkv.block(b * length, h * dh, length, dh);
      const MatrixD k = qkv.block(b * length, d + h * dh, length, dh);
      const MatrixD v = qkv.block(b * length, 2 * d + h * dh, length, dh);
      MatrixD s = q * k.transpose() / std::sqrt(static_cast<double>(dh));
      for (int i = 0; i < length; ++i) {
        for (int j = i + 1; j < length; ++j) s(i, j) = -INFINITY;
        const double m = s.row(i).maxCoeff();
        s.row(i) = (s.row(i).array() - m).exp().matrix();
        s.row(i) /= s.row(i).sum();
      }
      ctx.block(b * length, h * dh, length, dh) = s * v;
    }
  }
  MatrixD ref = ctx * wproj.transpose();
  ref.rowwise() += bproj.row(0);
  const double scale = ref.cwiseAbs().maxCoeff();
  EXPECT_LT((y.cast<double>() - ref).cwiseAbs().maxCoeff(), 1e-5 * scale);
}

TEST(AttentionTest, IsCausalAndKeepsItsWeights) {
  Rng rng(12);
  const int length = 6, d = 8, heads = 4;
  CausalSelfAttention<double> attn("attn", d, heads, false, 0.0);
  attn.Init(0.5, rng);
  MatrixD x = RandomMatrix(length, d, rng), y1(length, d), y2(length, d);
  attn.Forward(x, 1, length, false, rng, y1);
  const MatrixD weights = attn.attention_weights();
  ASSERT_EQ(weights.rows(), heads * length);
  for (int i = 0; i < heads * length; ++i) {
    const int q = i % length;
    EXPECT_NEAR(weights.row(i).sum(), 1.0, 1e-12);
    if (q + 1 < length) {
      EXPECT_EQ(weights.row(i).tail(length - q - 1).norm(), 0.0);
    }
  }
  // changing the last input changes only the last output
  x.row(length - 1) *= 3.0;
  attn.Forward(x, 1, length, false, rng, y2);
  EXPECT_EQ(y1.topRows(length - 1), y2.topRows(length - 1));
  EXPECT_NE(y1.row(length - 1), y2.row(length - 1));
}

TEST(AttentionTest, BatchRowsAreIndependent) {
  Rng rng(13);
  const int length = 4, d = 8;
  CausalSelfAttention<double> attn("attn", d, 2, true, 0.0);
  attn.Init(0.5, rng);
  MatrixD x = RandomMatrix(2 * length, d, rng), y(2 * length, d), y1(length, d);
  attn.Forward(x, 2, length, false, rng, y);
  const MatrixD second = x.bottomRows(length);
  attn.Forward(second, 1, length, false, rng, y1);
  EXPECT_LT((y.bottomRows(length) - y1).norm(), 1e-14);
}

}  // namespace
}  // namespace navlab::nn
