// Gradient checks and behaviour tests of the nn layers (navlab/nn/); the
// attention layer and the recurrent cells have theirs in nn_attention_test.cc
// and nn_recurrent_test.cc.
#include <cmath>
#include <cstdint>
#include <iostream>
#include <string>
#include <utility>
#include <vector>

#include <gtest/gtest.h>

#include "navlab/nn/activations.h"
#include "navlab/nn/adam.h"
#include "navlab/nn/attention.h"
#include "navlab/nn/dropout.h"
#include "navlab/nn/gemm.h"
#include "navlab/nn/gru.h"
#include "navlab/nn/layer_norm.h"
#include "navlab/nn/linear.h"
#include "navlab/nn/loss.h"
#include "navlab/nn/positional_embedding.h"
#include "testing/allocation_counter.h"
#include "testing/gradient_check.h"

namespace navlab::nn {
namespace {

using test_support::Dot;
using test_support::GradientError;
using test_support::MatrixD;
using test_support::ParameterGradientError;
using test_support::RandomMatrix;

constexpr double kTolerance = 1e-6;


TEST(LinearTest, GradientsMatchFiniteDifferences) {
  for (bool bias : {true, false}) {
    Rng rng(1);
    Linear<double> layer("fc", 5, 3, bias);
    layer.Init(0.5, rng);
    if (bias) layer.bias().value = RandomMatrix(1, 3, rng);
    MatrixD x = RandomMatrix(4, 5, rng), r = RandomMatrix(4, 3, rng);
    MatrixD y(4, 3), dx(4, 5);
    auto loss = [&] {
      layer.Forward(x, y);
      return Dot(y, r);
    };
    ParameterList<double> params;
    layer.CollectParameters(params);
    ZeroGrad(params);
    loss();
    layer.Backward(x, r, dx);
    EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
    EXPECT_LT(ParameterGradientError(params, loss), kTolerance);
    EXPECT_EQ(params.size(), bias ? 2u : 1u);
  }
}

TEST(LinearTest, WeightShapeFollowsPyTorch) {
  Linear<float> layer("embed", 24, 128);
  EXPECT_EQ(layer.weight().name, "embed.weight");
  EXPECT_EQ(layer.weight().shape, (std::vector<int64_t>{128, 24}));
  EXPECT_EQ(layer.weight().value.rows(), 128);
  EXPECT_EQ(layer.bias().shape, (std::vector<int64_t>{128}));
}

TEST(LayerNormTest, GradientsMatchFiniteDifferences) {
  Rng rng(2);
  LayerNorm<double> ln("ln", 6);
  ln.weight().value = RandomMatrix(1, 6, rng);
  ln.bias().value = RandomMatrix(1, 6, rng);
  MatrixD x = RandomMatrix(5, 6, rng, 3.0), r = RandomMatrix(5, 6, rng);
  MatrixD y(5, 6), dx(5, 6);
  auto loss = [&] {
    ln.Forward(x, y);
    return Dot(y, r);
  };
  ParameterList<double> params;
  ln.CollectParameters(params);
  ZeroGrad(params);
  loss();
  ln.Backward(r, dx);
  EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
  EXPECT_LT(ParameterGradientError(params, loss), kTolerance);
}

TEST(LayerNormTest, NormalisesEachRow) {
  Rng rng(3);
  LayerNorm<double> ln("ln", 8);
  MatrixD x = RandomMatrix(3, 8, rng, 5.0), y(3, 8);
  ln.Forward(x, y);
  for (int i = 0; i < 3; ++i) {
    EXPECT_NEAR(y.row(i).mean(), 0.0, 1e-12);
    EXPECT_NEAR(y.row(i).squaredNorm() / 8.0, 1.0, 1e-3);  // eps 1e-5
  }
}

template <typename Layer>
void CheckActivation(Layer& layer, MatrixD x) {
  Rng rng(4);
  MatrixD r = RandomMatrix(x.rows(), x.cols(), rng), y(x.rows(), x.cols()),
          dx(x.rows(), x.cols());
  auto loss = [&] {
    layer.Forward(x, y);
    return Dot(y, r);
  };
  loss();
  layer.Backward(r, dx);
  EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
}

TEST(ActivationTest, GeluGradientAndValues) {
  Rng rng(5);
  Gelu<double> gelu;
  CheckActivation(gelu, RandomMatrix(4, 7, rng, 2.0));
  MatrixD x(1, 3), y(1, 3);
  x << -1.0, 0.0, 2.0;
  gelu.Forward(x, y);
  // x * Phi(x), Phi from the error function.
  EXPECT_NEAR(y(0, 0), -0.15865525393145707, 1e-15);
  EXPECT_EQ(y(0, 1), 0.0);
  EXPECT_NEAR(y(0, 2), 1.9544997361036416, 1e-15);
}

TEST(ActivationTest, ReluGradient) {
  Rng rng(6);
  MatrixD x = RandomMatrix(4, 7, rng);
  // keep inputs away from the kink, where finite differences are undefined
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    if (std::abs(x.data()[i]) < 0.05) x.data()[i] = 0.5;
  }
  Relu<double> relu;
  CheckActivation(relu, x);
}

TEST(DropoutTest, SeededMaskRateAndScale) {
  Dropout<float> drop(0.4);
  Matrix<float> x = Matrix<float>::Ones(200, 500);
  Rng rng(7);
  drop.Forward(x, true, rng);
  const double zeros = static_cast<double>((x.array() == 0.0f).count()) / 1e5;
  EXPECT_NEAR(zeros, 0.4, 0.01);
  EXPECT_NEAR(x.maxCoeff(), 1.0 / 0.6, 1e-6);
  EXPECT_NEAR(x.mean(), 1.0, 0.01);  // inverted dropout keeps the mean
  // same seed, same mask
  Matrix<float> x2 = Matrix<float>::Ones(200, 500);
  Rng rng2(7);
  drop.Forward(x2, true, rng2);
  EXPECT_EQ(x, x2);
  // inactive: identity, and Backward too
  Matrix<float> x3 = Matrix<float>::Ones(2, 3);
  drop.Forward(x3, false, rng);
  EXPECT_EQ(x3, (Matrix<float>::Ones(2, 3)));
  drop.Backward(x3);
  EXPECT_EQ(x3, (Matrix<float>::Ones(2, 3)));
}

// FillMask's 32-at-a-time path (AVX-512, float) gives every element the
// value of the element-wise formula (the double instantiation always takes
// the formula), for any start, length and rate: heads and tails that do
// not fall on a group of four or a whole vector, parts of one mask, and the
// rates 0 and 1.
TEST(DropoutTest, VectorisedMaskMatchesTheFormula) {
#if !(defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512BW__))
  std::cout << "this build has no AVX-512 mask path: only the formula is checked\n";
#endif
  for (const double p : {0.0, 0.1, 0.4, 0.999, 1.0}) {
    const Dropout<float> drop(p);
    const Dropout<double> reference(p);
    const uint64_t threshold = static_cast<uint64_t>(p * 65536.0 + 0.5);
    const float scale = static_cast<float>(1.0 / (1.0 - p));
    for (const Eigen::Index first : {0, 1, 2, 3, 4, 5, 31, 32, 33, 1000, 4097}) {
      for (const Eigen::Index n : {0, 1, 3, 4, 31, 32, 33, 64, 67, 200}) {
        const uint64_t key = 0x1234567887654321ull + static_cast<uint64_t>(first * 1000 + n);
        std::vector<float> got(static_cast<size_t>(n) + 1, -1.0f);
        drop.FillMask(got.data(), first, n, key);
        std::vector<double> ref(static_cast<size_t>(n));
        reference.FillMask(ref.data(), first, n, key);
        for (Eigen::Index k = 0; k < n; ++k) {
          ASSERT_EQ(got[k], Dropout<float>::MaskValue(first + k, key, threshold, scale))
              << "p " << p << " first " << first << " n " << n << " k " << k;
          ASSERT_EQ(static_cast<double>(got[k]), ref[k] == 0.0 ? 0.0 : double{scale})
              << "p " << p << " first " << first << " n " << n << " k " << k;
        }
        EXPECT_EQ(got[n], -1.0f) << "wrote past n";
      }
    }
  }
}

TEST(DropoutTest, BackwardUsesTheForwardMask) {
  Dropout<double> drop(0.5);
  Rng rng(8);
  MatrixD x = RandomMatrix(6, 9, rng), r = RandomMatrix(6, 9, rng);
  auto loss = [&] {
    MatrixD y = x;
    Rng fixed(99);
    drop.Forward(y, true, fixed);
    return Dot(y, r);
  };
  loss();
  MatrixD dx = r;
  drop.Backward(dx);
  EXPECT_LT(GradientError(loss, x.data(), x.size(), dx.data()), kTolerance);
}

TEST(PositionalEmbeddingTest, GradientsMatchFiniteDifferences) {
  Rng rng(9);
  PositionalEmbedding<double> pos("pos", 6, 4);
  pos.Init(1.0, rng);
  const int batch = 3, length = 5;
  MatrixD x = RandomMatrix(batch * length, 4, rng), r = RandomMatrix(batch * length, 4, rng);
  auto loss = [&] {
    MatrixD y = x;
    pos.Forward(y, batch, length);
    return Dot(y, r);
  };
  ParameterList<double> params;
  pos.CollectParameters(params);
  ZeroGrad(params);
  loss();
  pos.Backward(r, batch, length);
  EXPECT_LT(ParameterGradientError(params, loss), kTolerance);
  EXPECT_EQ(params[0]->shape, (std::vector<int64_t>{1, 6, 4}));
  // the unused position 5 gets no gradient
  EXPECT_EQ(params[0]->grad.row(5).norm(), 0.0);
}

TEST(LossTest, DerivativesMatchFiniteDifferences) {
  for (LossKind kind : {LossKind::kMse, LossKind::kHuber}) {
    for (double e : {-3.0, -0.7, 0.2, 1.6}) {
      const double h = 1e-6;
      const double numeric =
          (ElementLoss(kind, e + h).loss - ElementLoss(kind, e - h).loss) / (2 * h);
      EXPECT_NEAR(ElementLoss(kind, e).grad, numeric, 1e-8);
    }
  }
  EXPECT_EQ(ElementLoss(LossKind::kMse, 3.0).loss, 9.0);
  EXPECT_EQ(ElementLoss(LossKind::kHuber, 3.0).loss, 2.5);
  EXPECT_EQ(ElementLoss(LossKind::kHuber, 0.5).loss, 0.125);
}

TEST(LossTest, WeightsMaskElements) {
  const double error[3] = {1.0, 2.0, 3.0}, weight[3] = {1.0, 0.0, 0.5};
  double grad[3];
  EXPECT_EQ(WeightedLoss(LossKind::kMse, error, weight, 3, grad), 1.0 + 4.5);
  EXPECT_EQ(grad[1], 0.0);
  EXPECT_EQ(grad[2], 3.0);
}

// Two Adam steps on one scalar, against the update written out by hand
// (PyTorch's formula).
TEST(AdamTest, MatchesTheClosedForm) {
  Parameter<double> p("w", 1, 1, {1});
  p.value(0, 0) = 1.0;
  Adam<double> adam({&p}, {.lr = 0.1});
  double m = 0, v = 0, w = 1.0;
  for (int t = 1; t <= 2; ++t) {
    const double g = 2.0 * w;  // d/dw of w^2
    p.grad(0, 0) = g;
    adam.Step();
    m = 0.9 * m + 0.1 * g;
    v = 0.999 * v + 0.001 * g * g;
    w -= 0.1 * (m / (1 - std::pow(0.9, t))) / (std::sqrt(v / (1 - std::pow(0.999, t))) + 1e-8);
    EXPECT_NEAR(p.value(0, 0), w, 1e-15);
  }
}

TEST(AdamTest, ClipsTheGlobalNorm) {
  Parameter<double> a("a", 1, 2, {2}), b("b", 1, 1, {1});
  a.grad << 3.0, 0.0;
  b.grad << 4.0;  // norm 5
  Adam<double> adam({&a, &b}, {.lr = 0.1, .max_grad_norm = 1.0});
  EXPECT_NEAR(adam.Step(), 5.0, 1e-15);
  EXPECT_NEAR(adam.GradNorm(), 1.0, 1e-6);
}

TEST(AdamTest, MinimisesAQuadratic) {
  Parameter<float> p("w", 1, 3, {3});
  p.value << 3.0f, -2.0f, 0.5f;
  Adam<float> adam({&p}, {.lr = 0.05});
  for (int i = 0; i < 500; ++i) {
    p.grad = 2.0f * p.value;
    adam.Step();
  }
  EXPECT_LT(p.value.norm(), 0.05f);
}

// Once warmed up, a forward and backward pass allocates nothing, even when
// an acting pass of another size comes in between.
TEST(NoAllocationTest, AttentionAndRecurrentLayers) {
  Rng rng(17);
  CausalSelfAttention<float> attn("attn", 16, 4, false, 0.4);
  attn.Init(0.02, rng);
  Gru<float> gru("gru", 16, 16);
  gru.Init(rng);
  LayerNorm<float> ln("ln", 16);
  Gelu<float> gelu;
  Matrix<float> x = Matrix<float>::Random(4 * 7, 16), y(4 * 7, 16), dx(4 * 7, 16);
  Matrix<float> small = Matrix<float>::Random(3, 16), small_y(3, 16);
  auto step = [&] {
    attn.Forward(x, 4, 7, true, rng, y);
    attn.Backward(y, dx);
    gru.Forward(x, 4, 7, nullptr, y);
    gru.Backward(y, dx);
    ln.Forward(x, y);
    ln.Backward(y, dx);
    gelu.Forward(x, y);
    gelu.Backward(y, dx);
    attn.Forward(small, 1, 3, false, rng, small_y);
    gru.Forward(small, 1, 3, nullptr, small_y);
  };
  step();
  const int64_t before = test_support::AllocationCount();
  step();
  EXPECT_EQ(test_support::AllocationCount(), before);
}

}  // namespace
}  // namespace navlab::nn
