// A recorder for the tests of agents' introspection (navlab/internals.h):
// it keeps every report since the last Clear().
#ifndef NAVLAB_TESTS_TESTING_INTERNALS_TESTING_H_
#define NAVLAB_TESTS_TESTING_INTERNALS_TESTING_H_

#include <span>
#include <vector>

#include "navlab/internals.h"

namespace navlab::test_support {

struct RecordedInternals : InternalsRecorder {
  struct Attention {
    int layer = 0, head = 0;
    std::vector<float> weights;
  };
  std::vector<Attention> attention;
  std::vector<std::vector<float>> hidden;

  void OnAttention(int layer, int head,
                   std::span<const float> weights) override {
    attention.push_back({layer, head, {weights.begin(), weights.end()}});
  }
  void OnHidden(std::span<const float> state) override {
    hidden.emplace_back(state.begin(), state.end());
  }
  void Clear() {
    attention.clear();
    hidden.clear();
  }
};

}  // namespace navlab::test_support

#endif  // NAVLAB_TESTS_TESTING_INTERNALS_TESTING_H_
