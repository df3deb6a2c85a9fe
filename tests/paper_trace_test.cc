// circular_mwm with dynamics = "paper-code" against traces recorded from the
// paper's published environment (tests/data/paper_traces/README.md):
// distances within 1e-4, identical colours, rewards and episode ends.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "registry.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;

struct Trace {
  std::vector<double> platform;
  double start_angle = 0.0;
  int64_t max_steps = 0;
  struct Row {
    int action;
    double reward;
    bool done;
    std::vector<double> observation;
  };
  std::vector<Row> rows;
};

std::vector<double> Numbers(const std::string& text, char sep) {
  std::vector<double> out;
  std::stringstream in(text);
  std::string item;
  while (std::getline(in, item, sep)) out.push_back(std::stod(item));
  return out;
}

Trace ReadTrace(const fs::path& path) {
  Trace t;
  std::ifstream in(path);
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind("# platform_position=[", 0) == 0) {
      const auto body = line.substr(21, line.size() - 22);
      t.platform = Numbers(body, ',');
    } else if (line.rfind("# start_angle=", 0) == 0) {
      t.start_angle = std::stod(line.substr(14));
    } else if (line.rfind("# max_steps=", 0) == 0) {
      t.max_steps = std::stoll(line.substr(12));
    } else if (!line.empty() && line[0] != '#' && line[0] != 's') {
      const auto v = Numbers(line, ',');
      t.rows.push_back({static_cast<int>(v[1]), v[2], v[3] != 0.0,
                        std::vector<double>(v.begin() + 4, v.end())});
    }
  }
  return t;
}

class PaperTrace : public ::testing::TestWithParam<int> {};

TEST_P(PaperTrace, CircularMwmReproducesThePublishedEnvironment) {
  const Trace trace = ReadTrace(fs::path(NAVLAB_TEST_DATA_DIR) / "paper_traces" /
                                ("trace_" + std::to_string(GetParam()) + ".csv"));
  ASSERT_EQ(trace.platform.size(), 2u);
  ASSERT_GT(trace.rows.size(), 1u);

  static const Registry registry = Registry::LoadDefault();
  const std::map<std::string, UserValue> user = {
      {"dynamics", {std::string("paper-code"), {}}},
      {"platform_position", {trace.platform, {}}},
      {"start", {std::string("angles"), {}}},
      {"start_angles", {std::vector<double>{trace.start_angle}, {}}},
      {"max_steps", {trace.max_steps, {}}},
  };
  const ParamSet params =
      ResolvePluginParams(registry, "circular_mwm", PluginKind::kEnv, user);
  const auto env = registry.MakeEnv("circular_mwm", params, EnvContext{0});

  StepResult r;
  env->Reset(0, r);
  double worst = 0.0;
  for (size_t t = 0; t < trace.rows.size(); ++t) {
    const auto& row = trace.rows[t];
    if (t > 0) env->Step(row.action, r);
    SCOPED_TRACE("step " + std::to_string(t));
    ASSERT_EQ(r.observation.size(), row.observation.size());
    for (size_t i = 0; i < row.observation.size(); i += 2) {
      const double d = std::abs(r.observation[i] - row.observation[i]);
      worst = std::max(worst, d);
      ASSERT_LE(d, 1e-4) << "distance o" << i;
      ASSERT_EQ(r.observation[i + 1], row.observation[i + 1]) << "colour o" << i + 1;
    }
    if (t > 0) {
      ASSERT_EQ(r.reward, row.reward);
      ASSERT_EQ(r.done(), row.done);
      // The published code treats every episode end as terminal.
      ASSERT_EQ(r.terminated, row.done);
    }
  }
  EXPECT_TRUE(r.done()) << "the trace ended, the environment did not";
  RecordProperty("worst_distance_error", std::to_string(worst));
}

INSTANTIATE_TEST_SUITE_P(AllTraces, PaperTrace, ::testing::Range(0, 8));

}  // namespace
}  // namespace navlab
