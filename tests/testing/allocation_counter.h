// Counts heap allocations made through operator new, so that tests can check
// that a hot path (Encode, Step) makes none once warmed up. Linking the
// navlab_testing object library replaces the global operator new/delete.
#ifndef NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_
#define NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_

namespace navlab::test_support {

// Allocations made so far by this process.
long AllocationCount();

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_ALLOCATION_COUNTER_H_
