// Counts heap allocations, so that tests can check that a hot path (Encode,
// Step, a training step) makes none once warmed up. Linking the
// navlab_testing object library replaces the global operator new/delete and,
// outside sanitizer builds, interposes malloc and friends (Eigen's
// allocations go through malloc).
#ifndef NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_
#define NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_

namespace navlab::test_support {

// Allocations made so far by this process.
long AllocationCount();

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_
