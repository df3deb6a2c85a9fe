// A minimal environment shared by the broken test plugins: the plugins are
// broken in how they are packaged, not in what they compute.
#ifndef NAVLAB_TESTS_BROKEN_PLUGINS_MINIMAL_ENV_H_
#define NAVLAB_TESTS_BROKEN_PLUGINS_MINIMAL_ENV_H_

#include "navlab/plugin.h"

namespace navlab_test {

class MinimalEnv : public navlab::Environment {
 public:
  MinimalEnv() {
    spec_.name = "minimal";
    spec_.observation.elements.resize(1);
    spec_.num_actions = 1;
    spec_.action_names = {"noop"};
    spec_.max_episode_steps = 1;
  }
  const navlab::EnvSpec& spec() const override { return spec_; }
  void Reset(uint64_t, navlab::StepResult& out) override {
    out = navlab::StepResult{};
    out.observation.assign(1, 0.0f);
  }
  void Step(int, navlab::StepResult& out) override {
    out.observation.assign(1, 0.0f);
    out.truncated = true;
  }

 private:
  navlab::EnvSpec spec_;
};

inline navlab::PluginDescriptor MinimalDescriptor(const char* name) {
  navlab::PluginDescriptor d;
  d.name = name;
  d.kind = navlab::PluginKind::kEnv;
  d.summary = "A test plugin.";
  d.make_env = [](const navlab::ParamSet&, const navlab::EnvContext&) {
    return std::make_unique<MinimalEnv>();
  };
  return d;
}

}  // namespace navlab_test

#endif  // NAVLAB_TESTS_BROKEN_PLUGINS_MINIMAL_ENV_H_
