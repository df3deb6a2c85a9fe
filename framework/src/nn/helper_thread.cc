#include "navlab/nn/helper_thread.h"

#include <utility>

namespace navlab::nn {

namespace {
thread_local HelperThread* t_helper = nullptr;
}  // namespace

HelperThread::HelperThread() : thread_([this] { Loop(); }) {}

HelperThread::~HelperThread() {
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();
  thread_.join();
}

void HelperThread::Start(void (*fn)(void*), void* arg) {
  {
    const std::lock_guard<std::mutex> lock(mutex_);
    fn_ = fn;
    arg_ = arg;
    precision_ = ActiveGemmPrecision();
    error_ = nullptr;
    pending_ = true;
  }
  cv_.notify_all();
}

void HelperThread::Wait() {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [this] { return !pending_; });
  if (error_) std::rethrow_exception(std::exchange(error_, nullptr));
}

void HelperThread::WaitQuietly() noexcept {
  std::unique_lock<std::mutex> lock(mutex_);
  cv_.wait(lock, [this] { return !pending_; });
  error_ = nullptr;
}

void HelperThread::Loop() {
  std::unique_lock<std::mutex> lock(mutex_);
  for (;;) {
    cv_.wait(lock, [this] { return pending_ || stop_; });
    if (!pending_) return;  // stopped
    void (*fn)(void*) = fn_;
    void* arg = arg_;
    const GemmPrecision precision = precision_;
    lock.unlock();
    std::exception_ptr error;
    try {
      const ScopedGemmPrecision scope(precision);
      fn(arg);
    } catch (...) {
      error = std::current_exception();
    }
    lock.lock();
    error_ = error;
    pending_ = false;
    cv_.notify_all();
  }
}

HelperThread* ActiveHelper() { return t_helper; }

ScopedHelper::ScopedHelper(HelperThread* helper) : saved_(t_helper) { t_helper = helper; }

ScopedHelper::~ScopedHelper() { t_helper = saved_; }

}  // namespace navlab::nn
