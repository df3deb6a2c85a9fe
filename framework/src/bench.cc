#include "bench.h"

#include <fmt/format.h>

#include <chrono>
#include <thread>

#include "navlab/random.h"

namespace navlab {

namespace {

ParamSet Defaults(const LoadedPlugin& p) {
  return ResolveParams(p.descriptor->name, p.descriptor->params,
                       p.descriptor->presets, {});
}

// Steps `env` (through `encoder` if non-null) with random actions for about
// `seconds`, timing batches of steps so the clock is read rarely.
BenchResult BenchEnv(Environment& env, ObservationEncoder* encoder,
                     const std::string& name, double seconds) {
  // Actions drawn up front: the benchmark times the environment, not the RNG.
  Rng rng(1);
  std::vector<int> actions(4096);
  for (int& a : actions) {
    a = static_cast<int>(rng.UniformInt(static_cast<uint64_t>(env.spec().num_actions)));
  }
  std::vector<float> encoded(
      encoder ? static_cast<size_t>(encoder->output_spec().size()) : 0);
  StepResult r;
  uint64_t episode = 0;
  env.Reset(episode, r);
  int64_t steps = 0;
  size_t next = 0;
  auto run = [&](int64_t n) {
    for (int64_t i = 0; i < n; ++i) {
      if (r.done()) {
        env.Reset(++episode, r);
        if (encoder) encoder->Reset();
      }
      const int a = actions[next++ & (actions.size() - 1)];
      env.Step(a, r);
      if (encoder) encoder->Encode(r.observation, a, encoded);
    }
    steps += n;
  };
  run(10000);  // warm-up
  steps = 0;
  const auto start = std::chrono::steady_clock::now();
  double elapsed = 0.0;
  while (elapsed < seconds) {
    run(100000);
    elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  BenchResult b;
  b.name = name;
  b.unit = "steps/s";
  b.ops = steps;
  b.rate = static_cast<double>(steps) / elapsed;
  b.ns_per_op = 1e9 * elapsed / static_cast<double>(steps);
  return b;
}

}  // namespace

std::vector<BenchResult> RunBenchmarks(const Registry& registry, double seconds) {
  std::vector<BenchResult> out;
  for (const auto* env_plugin : registry.List(PluginKind::kEnv)) {
    const std::string env_name = env_plugin->descriptor->name;
    auto env = registry.MakeEnv(env_name, Defaults(*env_plugin), EnvContext{0});
    out.push_back(BenchEnv(*env, nullptr, "env " + env_name, seconds));
    for (const auto* enc_plugin : registry.List(PluginKind::kEncoder)) {
      EncoderContext context{env->spec().observation, &env->spec()};
      auto encoder = registry.MakeEncoder(enc_plugin->descriptor->name,
                                          Defaults(*enc_plugin), context);
      out.push_back(BenchEnv(*env, encoder.get(),
                             fmt::format("env {} + {}", env_name,
                                         enc_plugin->descriptor->name),
                             seconds));
    }
  }
  return out;
}

std::string BenchTable(const std::vector<BenchResult>& results) {
  size_t width = 9;
  for (const auto& r : results) width = std::max(width, r.name.size());
  std::string out = fmt::format("{:<{}}  {:>14}  {:>10}\n", "benchmark", width,
                                "rate", "ns/op");
  for (const auto& r : results) {
    out += fmt::format("{:<{}}  {:>8.2f} M {:<4}  {:>10.1f}\n", r.name, width,
                       r.rate / 1e6, r.unit == "steps/s" ? "st/s" : r.unit,
                       r.ns_per_op);
  }
  return out;
}

std::string BenchJson(const std::vector<BenchResult>& results) {
  std::string out = fmt::format(
      "{{\n  \"threads\": 1,\n  \"hardware_concurrency\": {},\n  \"results\": [\n",
      std::thread::hardware_concurrency());
  for (size_t i = 0; i < results.size(); ++i) {
    const auto& r = results[i];
    out += fmt::format(
        "    {{\"name\": \"{}\", \"unit\": \"{}\", \"rate\": {:.6g}, "
        "\"ns_per_op\": {:.6g}, \"ops\": {}}}{}\n",
        r.name, r.unit, r.rate, r.ns_per_op, r.ops,
        i + 1 < results.size() ? "," : "");
  }
  return out + "  ]\n}\n";
}

}  // namespace navlab
