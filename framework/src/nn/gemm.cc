#include "navlab/nn/gemm.h"

#include <algorithm>
#include <atomic>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <tuple>
#include <type_traits>
#include <vector>

#if defined(__AVX512BF16__)
#include <immintrin.h>
#endif

#include <fmt/format.h>

#include "navlab/error.h"

#if NAVLAB_HAVE_ONEDNN
#include <omp.h>
#include <oneapi/dnnl/dnnl.h>
#include <oneapi/dnnl/dnnl.hpp>
#endif

namespace navlab::nn {
namespace {

GemmBackend DefaultBackend() {
  if (const char* env = std::getenv("NAVLAB_GEMM"); env != nullptr && *env != '\0') {
    const std::optional<GemmBackend> parsed = ParseGemmBackend(env);
    if (!parsed) {
      throw Error(fmt::format("NAVLAB_GEMM={}: unknown GEMM backend; use eigen or onednn", env));
    }
    if (!GemmBackendAvailable(*parsed)) {
      throw Error(fmt::format(
          "NAVLAB_GEMM={}: this build has no oneDNN (install libdnnl-dev and rebuild)", env));
    }
    return *parsed;
  }
  return GemmBackendAvailable(GemmBackend::kOneDnn) ? GemmBackend::kOneDnn
                                                    : GemmBackend::kEigen;
}

// -1: not read yet.
std::atomic<int> g_backend{-1};

thread_local GemmPrecision t_precision = GemmPrecision::kFp32;

#if NAVLAB_HAVE_ONEDNN
// oneDNN on one thread in the calling thread: trials run one per core, and a
// product split over threads would sum in a thread-count-dependent order. A
// thread's OpenMP setting is its own, so set it on its first product.
void UseOneThread() {
  thread_local bool single_threaded = false;
  if (!single_threaded) {
    omp_set_num_threads(1);
    single_threaded = true;
  }
}

// Whether oneDNN has a bf16 matmul on this CPU (2.6 has one from AVX512_CORE
// up, emulated there and native with AVX512_BF16; none with AVX2 alone).
// Asked once, by building a small primitive.
bool OneDnnHasBf16() {
  static const bool has = [] {
    using dnnl::memory;
    try {
      const dnnl::engine engine(dnnl::engine::kind::cpu, 0);
      const memory::dim d = kBf16MinDim;
      const memory::desc a({d, d}, memory::data_type::bf16, memory::dims{d, 1});
      const memory::desc c({d, d}, memory::data_type::f32, memory::dims{d, 1});
      const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(a, a, c), engine);
      return true;
    } catch (const dnnl::error&) {
      return false;
    }
  }();
  return has;
}
#endif

}  // namespace

GemmBackend ActiveGemmBackend() {
  int b = g_backend.load(std::memory_order_relaxed);
  if (b < 0) {
    b = static_cast<int>(DefaultBackend());
    g_backend.store(b, std::memory_order_relaxed);
  }
  return static_cast<GemmBackend>(b);
}

void SetGemmBackend(GemmBackend backend) {
  if (!GemmBackendAvailable(backend)) {
    throw Error(fmt::format("GEMM backend {} is not built in (install libdnnl-dev and rebuild)",
                            GemmBackendName(backend)));
  }
  g_backend.store(static_cast<int>(backend), std::memory_order_relaxed);
}

bool GemmBackendAvailable(GemmBackend backend) {
  if (backend == GemmBackend::kEigen) return true;
  return NAVLAB_HAVE_ONEDNN != 0;
}

std::string_view GemmBackendName(GemmBackend backend) {
  return backend == GemmBackend::kEigen ? "eigen" : "onednn";
}

std::optional<GemmBackend> ParseGemmBackend(std::string_view name) {
  if (name == "eigen") return GemmBackend::kEigen;
  if (name == "onednn") return GemmBackend::kOneDnn;
  return std::nullopt;
}

std::string GemmBackendDescription() {
  if (ActiveGemmBackend() == GemmBackend::kEigen) {
    return fmt::format("eigen {}.{}.{}", EIGEN_WORLD_VERSION, EIGEN_MAJOR_VERSION,
                       EIGEN_MINOR_VERSION);
  }
#if NAVLAB_HAVE_ONEDNN
  const dnnl_version_t* v = dnnl_version();
  return fmt::format("onednn {}.{}.{} (dnnl_sgemm, one thread per trial{})", v->major, v->minor,
                     v->patch,
                     OneDnnHasBf16() ? ""
                                     : "; no bf16 matmul on this CPU: bf16 products run as "
                                       "Eigen's fp32 products of the rounded operands");
#else
  return "onednn";
#endif
}

void OneDnnSgemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n, Eigen::Index k,
                 float alpha, const float* a, Eigen::Index lda, const float* b,
                 Eigen::Index ldb, float beta, float* c, Eigen::Index ldc) {
#if NAVLAB_HAVE_ONEDNN
  if (m == 0 || n == 0) return;
  UseOneThread();
  // oneDNN rejects leading dimensions below the row length, which an empty
  // or one-row view may report; they are never read then.
  const Eigen::Index a_cols = trans_a ? m : k;
  const Eigen::Index b_cols = trans_b ? k : n;
  lda = std::max<Eigen::Index>({lda, a_cols, 1});
  ldb = std::max<Eigen::Index>({ldb, b_cols, 1});
  ldc = std::max<Eigen::Index>({ldc, n, 1});
  const dnnl_status_t status =
      dnnl_sgemm(trans_a ? 'T' : 'N', trans_b ? 'T' : 'N', m, n, k, alpha, a, lda, b, ldb,
                 beta, c, ldc);
  if (status != dnnl_success) {
    throw Error(fmt::format("dnnl_sgemm failed (status {}) for m={} n={} k={}",
                            static_cast<int>(status), m, n, k));
  }
#else
  (void)trans_a, (void)trans_b, (void)m, (void)n, (void)k, (void)alpha, (void)a, (void)lda;
  (void)b, (void)ldb, (void)beta, (void)c, (void)ldc;
  throw Error("oneDNN is not built in");
#endif
}

GemmPrecision ActiveGemmPrecision() { return t_precision; }

std::string_view GemmPrecisionName(GemmPrecision precision) {
  return precision == GemmPrecision::kFp32 ? "fp32" : "bf16";
}

std::optional<GemmPrecision> ParseGemmPrecision(std::string_view name) {
  if (name == "fp32") return GemmPrecision::kFp32;
  if (name == "bf16") return GemmPrecision::kBf16;
  return std::nullopt;
}

ScopedGemmPrecision::ScopedGemmPrecision(GemmPrecision precision) : saved_(t_precision) {
  t_precision = precision;
}

ScopedGemmPrecision::~ScopedGemmPrecision() { t_precision = saved_; }

namespace {

// RoundToBf16, inlined into the packing loop (the exported function may be
// interposed, so the compiler does not inline it). The same as AVX512_BF16's
// VCVTNE2PS2BF16, which PackRounded uses where the CPU has it: round to
// nearest even, subnormal inputs to zero of the same sign, NaN stays NaN.
inline uint16_t Bf16Bits(float x) {
  uint32_t u;
  std::memcpy(&u, &x, sizeof u);
  // a NaN keeps its sign and becomes a quiet NaN (rounding could carry it
  // into infinity)
  const uint32_t nan = (u >> 16) | 0x40u;
  const uint32_t zero = (u >> 16) & 0x8000u;
  const uint32_t rounded = (u + 0x7fffu + ((u >> 16) & 1u)) >> 16;
  const uint32_t finite = (u & 0x7f800000u) == 0 ? zero : rounded;
  return static_cast<uint16_t>((u & 0x7fffffffu) > 0x7f800000u ? nan : finite);
}

// The rows x cols matrix at `x` (row stride ld) rounded to bf16, densely
// packed (row stride cols) into `out`: as bf16 bits (Out = uint16_t, for
// oneDNN) or widened back to float (Out = float, Eigen's reference path).
template <typename Out>
void PackRounded(const float* x, Eigen::Index rows, Eigen::Index cols, Eigen::Index ld,
                 std::vector<Out>& out) {
  const size_t size = static_cast<size_t>(rows * cols);
  if (out.size() < size) out.resize(size);
  Out* dst = out.data();
  for (Eigen::Index r = 0; r < rows; ++r) {
    const float* src = x + r * ld;
    Eigen::Index j = 0;
    if constexpr (std::is_same_v<Out, uint16_t>) {
#if defined(__AVX512BF16__)
      // one instruction per 32 values (the integer rounding below takes
      // about ten per 16); tests/gemm_test.cc holds both to the same bits
      for (; j + 32 <= cols; j += 32) {
        const __m512bh packed =
            _mm512_cvtne2ps_pbh(_mm512_loadu_ps(src + j + 16), _mm512_loadu_ps(src + j));
        _mm512_storeu_si512(dst + j, reinterpret_cast<const __m512i&>(packed));
      }
#endif
      for (; j < cols; ++j) dst[j] = Bf16Bits(src[j]);
    } else {
      for (; j < cols; ++j) {
        const uint32_t u = static_cast<uint32_t>(Bf16Bits(src[j])) << 16;
        std::memcpy(dst + j, &u, sizeof u);
      }
    }
    dst += cols;
  }
}

#if NAVLAB_HAVE_ONEDNN
// oneDNN's bf16 matmul for one shape, layout and beta, with its memory
// objects; the operands' addresses are set per product.
struct Bf16Matmul {
  dnnl::matmul primitive;
  dnnl::memory a, b, c;
  // its own scratchpad (oneDNN's default allocates one per execution)
  std::vector<uint8_t> scratchpad_buffer;
  dnnl::memory scratchpad;
};

void OneDnnBf16Gemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n,
                    Eigen::Index k, const uint16_t* a, const uint16_t* b, bool accumulate,
                    float* c, Eigen::Index ldc) {
  using dnnl::memory;
  UseOneThread();
  thread_local dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  thread_local dnnl::stream stream(engine);
  // Every network has a handful of shapes; the map stays small.
  using Key = std::tuple<bool, bool, Eigen::Index, Eigen::Index, Eigen::Index, Eigen::Index,
                         bool>;
  thread_local std::map<Key, Bf16Matmul> cache;
  const Key key{trans_a, trans_b, m, n, k, ldc, accumulate};
  auto it = cache.find(key);
  if (it == cache.end()) {
    // A and B are packed densely as stored: op(A) = A^T is A's memory read
    // with swapped strides.
    const memory::desc a_desc({m, k}, memory::data_type::bf16,
                              trans_a ? memory::dims{1, m} : memory::dims{k, 1});
    const memory::desc b_desc({k, n}, memory::data_type::bf16,
                              trans_b ? memory::dims{1, k} : memory::dims{n, 1});
    const memory::desc c_desc({m, n}, memory::data_type::f32, memory::dims{ldc, 1});
    dnnl::primitive_attr attr;
    attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
    if (accumulate) {
      dnnl::post_ops ops;
      ops.append_sum(1.0f);
      attr.set_post_ops(ops);
    }
    try {
      const dnnl::matmul::primitive_desc pd(dnnl::matmul::desc(a_desc, b_desc, c_desc), attr,
                                            engine);
      Bf16Matmul mm{dnnl::matmul(pd), memory(a_desc, engine, nullptr),
                    memory(b_desc, engine, nullptr), memory(c_desc, engine, nullptr),
                    std::vector<uint8_t>(std::max<size_t>(pd.scratchpad_desc().get_size(), 1)),
                    memory()};
      mm.scratchpad = memory(pd.scratchpad_desc(), engine, mm.scratchpad_buffer.data());
      it = cache.emplace(key, std::move(mm)).first;
    } catch (const dnnl::error& e) {
      throw Error(fmt::format("oneDNN has no bf16 matmul for m={} n={} k={}: {}", m, n, k,
                              e.what()));
    }
  }
  Bf16Matmul& mm = it->second;
  mm.a.set_data_handle(const_cast<uint16_t*>(a));
  mm.b.set_data_handle(const_cast<uint16_t*>(b));
  mm.c.set_data_handle(c);
  // The C call with the arguments on the stack: the C++ execute() builds an
  // std::unordered_map of them for every product. (oneDNN 2.6 still builds
  // one inside: a few small allocations per product that navlab cannot
  // avoid; its own buffers stay put.)
  const dnnl_exec_arg_t args[] = {{DNNL_ARG_SRC, mm.a.get()},
                                  {DNNL_ARG_WEIGHTS, mm.b.get()},
                                  {DNNL_ARG_DST, mm.c.get()},
                                  {DNNL_ARG_SCRATCHPAD, mm.scratchpad.get()}};
  const dnnl_status_t status =
      dnnl_primitive_execute(mm.primitive.get(), stream.get(), 4, args);
  if (status != dnnl_success) {
    throw Error(fmt::format("oneDNN's bf16 matmul failed (status {}) for m={} n={} k={}",
                            static_cast<int>(status), m, n, k));
  }
}
#endif

// Whether a bf16 product runs oneDNN's bf16 matmul; otherwise it runs as
// Eigen's fp32 product of the rounded operands (the reference path).
bool UsesOneDnnBf16() {
#if NAVLAB_HAVE_ONEDNN
  return ActiveGemmBackend() == GemmBackend::kOneDnn && OneDnnHasBf16();
#else
  return false;
#endif
}

}  // namespace

bool Bf16MatmulNative() { return UsesOneDnnBf16(); }

uint16_t RoundToBf16(float x) { return Bf16Bits(x); }

void Bf16Operand::Round(const float* x, Eigen::Index rows, Eigen::Index cols,
                        Eigen::Index ld) {
  source_ = x;
  rows_ = rows;
  cols_ = cols;
  ld_ = ld;
  backend_ = -1;
  if (ActiveGemmPrecision() != GemmPrecision::kBf16) return;
  const GemmBackend backend = ActiveGemmBackend();
  if (UsesOneDnnBf16()) {
    PackRounded(x, rows, cols, ld, bits_);
  } else {
    PackRounded(x, rows, cols, ld, widened_);
  }
  backend_ = static_cast<int>(backend);
}

bool Bf16Operand::Holds(const float* x, Eigen::Index rows, Eigen::Index cols,
                        Eigen::Index ld) const {
  return backend_ == static_cast<int>(ActiveGemmBackend()) && x == source_ && rows == rows_ &&
         cols == cols_ && (rows <= 1 || ld == ld_);
}

void Bf16Gemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n, Eigen::Index k,
              const float* a, Eigen::Index lda, const float* b, Eigen::Index ldb,
              bool accumulate, float* c, Eigen::Index ldc, const Bf16Operand* b_rounded) {
  if (m == 0 || n == 0) return;
  using RowMajor = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using CMap = Eigen::Map<RowMajor, 0, Eigen::OuterStride<>>;
  CMap c_map(c, m, n, Eigen::OuterStride<>(ldc));
  if (k == 0) {
    if (!accumulate) c_map.setZero();
    return;
  }
  // as stored: op(A) is m x k, A is (trans_a ? k x m : m x k)
  const Eigen::Index a_rows = trans_a ? k : m, a_cols = trans_a ? m : k;
  const Eigen::Index b_rows = trans_b ? n : k, b_cols = trans_b ? k : n;
  const bool b_held = b_rounded != nullptr && b_rounded->Holds(b, b_rows, b_cols, ldb);
#if NAVLAB_HAVE_ONEDNN
  if (UsesOneDnnBf16()) {
    thread_local std::vector<uint16_t> a16, b16;
    PackRounded(a, a_rows, a_cols, lda, a16);
    if (!b_held) PackRounded(b, b_rows, b_cols, ldb, b16);
    OneDnnBf16Gemm(trans_a, trans_b, m, n, k, a16.data(),
                   b_held ? b_rounded->bits() : b16.data(), accumulate, c,
                   std::max<Eigen::Index>(ldc, n));
    return;
  }
#endif
  thread_local std::vector<float> a32, b32;
  PackRounded(a, a_rows, a_cols, lda, a32);
  if (!b_held) PackRounded(b, b_rows, b_cols, ldb, b32);
  const Eigen::Map<const RowMajor> a_map(a32.data(), a_rows, a_cols);
  const Eigen::Map<const RowMajor> b_map(b_held ? b_rounded->widened() : b32.data(), b_rows,
                                         b_cols);
  internal::EigenMatMul(a_map, trans_a, b_map, trans_b, c_map, accumulate);
}

}  // namespace navlab::nn
