#include "allocation_counter.h"

#include <atomic>
#include <cstdlib>
#include <new>

// Every replaceable form of the global operator new/delete is replaced, all
// on malloc/free, so that no pair mixes this allocator with another one (the
// sanitizers' own operators, for instance).
//
// Outside the sanitizer builds the C allocation functions are interposed too
// (on glibc's __libc_* entry points), because Eigen allocates with malloc,
// not operator new. Under ASan, which owns malloc, only operator new counts.

#if defined(__SANITIZE_ADDRESS__)
#define NAVLAB_COUNT_MALLOC 0
#else
#define NAVLAB_COUNT_MALLOC 1
#endif

namespace {

std::atomic<long> g_allocations{0};

void Count() { g_allocations.fetch_add(1, std::memory_order_relaxed); }

}  // namespace

#if NAVLAB_COUNT_MALLOC
#include <cerrno>

extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* __libc_memalign(std::size_t, std::size_t);
void __libc_free(void*);

void* malloc(std::size_t n) {
  Count();
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t size) {
  Count();
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t n) {
  Count();
  return __libc_realloc(p, n);
}
void* memalign(std::size_t a, std::size_t n) {
  Count();
  return __libc_memalign(a, n);
}
void* aligned_alloc(std::size_t a, std::size_t n) {
  Count();
  return __libc_memalign(a, n);
}
int posix_memalign(void** out, std::size_t a, std::size_t n) {
  Count();
  void* p = __libc_memalign(a, n);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) { __libc_free(p); }
}  // extern "C"
#endif

namespace {

// operator new counts once: through the interposed malloc, or here.
void* Allocate(std::size_t n) {
  if (!NAVLAB_COUNT_MALLOC) Count();
  return std::malloc(n ? n : 1);
}

void* AllocateAligned(std::size_t n, std::align_val_t align) {
  if (!NAVLAB_COUNT_MALLOC) Count();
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
