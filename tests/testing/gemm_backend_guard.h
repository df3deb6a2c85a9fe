// Restores the GEMM backend (navlab/nn/gemm.h: a setting for every thread)
// that a test switches with SetGemmBackend, also when the test fails early.
#ifndef NAVLAB_TESTS_TESTING_GEMM_BACKEND_GUARD_H_
#define NAVLAB_TESTS_TESTING_GEMM_BACKEND_GUARD_H_

#include "navlab/nn/gemm.h"

namespace navlab::test_support {

class GemmBackendGuard {
 public:
  GemmBackendGuard() : saved_(nn::ActiveGemmBackend()) {}
  ~GemmBackendGuard() { nn::SetGemmBackend(saved_); }
  GemmBackendGuard(const GemmBackendGuard&) = delete;
  GemmBackendGuard& operator=(const GemmBackendGuard&) = delete;

 private:
  nn::GemmBackend saved_;
};

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_GEMM_BACKEND_GUARD_H_
