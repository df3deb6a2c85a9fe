#include "navlab/nn/gemm.h"

#include <atomic>
#include <cstdlib>
#include <string>

#include <fmt/format.h>

#include "navlab/error.h"

#if NAVLAB_HAVE_ONEDNN
#include <omp.h>
#include <oneapi/dnnl/dnnl.h>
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
  return fmt::format("onednn {}.{}.{} (dnnl_sgemm, one thread per trial)", v->major, v->minor,
                     v->patch);
#else
  return "onednn";
#endif
}

void OneDnnSgemm(bool trans_a, bool trans_b, Eigen::Index m, Eigen::Index n, Eigen::Index k,
                 float alpha, const float* a, Eigen::Index lda, const float* b,
                 Eigen::Index ldb, float beta, float* c, Eigen::Index ldc) {
#if NAVLAB_HAVE_ONEDNN
  if (m == 0 || n == 0) return;
  // One thread per calling thread: trials run one per core, and a product
  // split over threads would sum in a thread-count-dependent order. A
  // thread's OpenMP setting is its own, so set it on its first product.
  thread_local bool single_threaded = false;
  if (!single_threaded) {
    omp_set_num_threads(1);
    single_threaded = true;
  }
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

}  // namespace navlab::nn
