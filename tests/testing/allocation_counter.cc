#include "allocation_counter.h"

#include <atomic>
#include <cstdlib>
#include <new>

// Every replaceable form of the global operator new/delete is replaced, all
// on malloc/free, so that no pair mixes this allocator with another one (the
// sanitizers' own operators, for instance).

namespace {

std::atomic<long> g_allocations{0};

void* Allocate(std::size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return std::malloc(n ? n : 1);
}

void* AllocateAligned(std::size_t n, std::align_val_t align) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  const auto a = static_cast<std::size_t>(align);
  return std::aligned_alloc(a, (n + a - 1) / a * a);
}

}  // namespace

namespace navlab::test_support {
long AllocationCount() { return g_allocations.load(); }
}  // namespace navlab::test_support

// Not inlined, so that g++ does not pair malloc/free with new/delete
// expressions and elide them.
#define NAVLAB_NOINLINE __attribute__((noinline))

NAVLAB_NOINLINE void* operator new(std::size_t n) {
  if (void* p = Allocate(n)) return p;
  throw std::bad_alloc();
}
NAVLAB_NOINLINE void* operator new[](std::size_t n) {
  if (void* p = Allocate(n)) return p;
  throw std::bad_alloc();
}
NAVLAB_NOINLINE void* operator new(std::size_t n, const std::nothrow_t&) noexcept {
  return Allocate(n);
}
NAVLAB_NOINLINE void* operator new[](std::size_t n, const std::nothrow_t&) noexcept {
  return Allocate(n);
}
NAVLAB_NOINLINE void* operator new(std::size_t n, std::align_val_t a) {
  if (void* p = AllocateAligned(n, a)) return p;
  throw std::bad_alloc();
}
NAVLAB_NOINLINE void* operator new[](std::size_t n, std::align_val_t a) {
  if (void* p = AllocateAligned(n, a)) return p;
  throw std::bad_alloc();
}
NAVLAB_NOINLINE void* operator new(std::size_t n, std::align_val_t a,
                                   const std::nothrow_t&) noexcept {
  return AllocateAligned(n, a);
}
NAVLAB_NOINLINE void* operator new[](std::size_t n, std::align_val_t a,
                                     const std::nothrow_t&) noexcept {
  return AllocateAligned(n, a);
}

NAVLAB_NOINLINE void operator delete(void* p) noexcept { std::free(p); }
NAVLAB_NOINLINE void operator delete[](void* p) noexcept { std::free(p); }
NAVLAB_NOINLINE void operator delete(void* p, std::size_t) noexcept { std::free(p); }
NAVLAB_NOINLINE void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
NAVLAB_NOINLINE void operator delete(void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete[](void* p, const std::nothrow_t&) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete(void* p, std::align_val_t) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete[](void* p, std::align_val_t) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete(void* p, std::align_val_t,
                                     const std::nothrow_t&) noexcept {
  std::free(p);
}
NAVLAB_NOINLINE void operator delete[](void* p, std::align_val_t,
                                       const std::nothrow_t&) noexcept {
  std::free(p);
}
