// A second thread for a network's computation, and the scope in which the
// layers use it.
//
// An agent with AgentContext::num_threads >= 2 owns a HelperThread. It runs
// work that no later step depends on right away on it (the DQN agents: the
// target network's forward pass), and opens a ScopedHelper around a backward
// pass: inside it, Linear::Backward and the GRU compute their weight
// gradients on the helper while the calling thread computes the input
// gradient. Every product is the same call as on one thread (oneDNN runs
// one thread per calling thread), so the bits do not depend on whether a
// helper is there.
#ifndef NAVLAB_NN_HELPER_THREAD_H_
#define NAVLAB_NN_HELPER_THREAD_H_

#include <condition_variable>
#include <exception>
#include <mutex>
#include <thread>
#include <type_traits>

#include <Eigen/Core>

#include "navlab/export.h"
#include "navlab/nn/gemm.h"

namespace navlab::nn {

// One task at a time: Start() hands fn(arg) to the thread and returns;
// Wait() waits for it and rethrows what it threw. The task runs in the
// GEMM precision of the thread that started it. A thread of its own for the
// object's life, so that its thread-local state (oneDNN's primitives, the
// bf16 buffers) is built once. Start and Wait allocate nothing.
class NAVLAB_API HelperThread {
 public:
  HelperThread();
  ~HelperThread();
  HelperThread(const HelperThread&) = delete;
  HelperThread& operator=(const HelperThread&) = delete;

  void Start(void (*fn)(void*), void* arg);
  void Wait();
  // Wait() that drops the task's exception: for a caller that is already
  // unwinding one of its own.
  void WaitQuietly() noexcept;

 private:
  void Loop();

  void (*fn_)(void*) = nullptr;
  void* arg_ = nullptr;
  GemmPrecision precision_ = GemmPrecision::kFp32;
  std::mutex mutex_;
  std::condition_variable cv_;
  bool pending_ = false;
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread thread_;  // last: it starts in the constructor
};

// The calling thread's helper inside a ScopedHelper, else nullptr.
NAVLAB_API HelperThread* ActiveHelper();

// Makes `helper` (may be nullptr: none) the calling thread's helper until
// the end of the scope; restores the previous one.
class NAVLAB_API ScopedHelper {
 public:
  explicit ScopedHelper(HelperThread* helper);
  ~ScopedHelper();
  ScopedHelper(const ScopedHelper&) = delete;
  ScopedHelper& operator=(const ScopedHelper&) = delete;

 private:
  HelperThread* saved_;
};

// Whether a product of m x k by k x n is worth handing to a helper: a
// hand-over costs a few microseconds.
constexpr bool WorthAHelper(Eigen::Index m, Eigen::Index n, Eigen::Index k) {
  return m * n * k >= (Eigen::Index{1} << 20);
}

// Runs first() on the calling thread's helper and second() here, at the same
// time, when there is a helper and `worth_it` (WorthAHelper); else first()
// then second(), here. Either way both have finished when it returns.
template <typename First, typename Second>
void InParallel(bool worth_it, First&& first, Second&& second) {
  HelperThread* helper = worth_it ? ActiveHelper() : nullptr;
  if (helper == nullptr) {
    first();
    second();
    return;
  }
  helper->Start([](void* f) { (*static_cast<std::remove_reference_t<First>*>(f))(); },
                static_cast<void*>(&first));
  try {
    second();
  } catch (...) {
    helper->WaitQuietly();
    throw;
  }
  helper->Wait();
}

}  // namespace navlab::nn

#endif  // NAVLAB_NN_HELPER_THREAD_H_
