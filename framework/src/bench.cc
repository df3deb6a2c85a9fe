#include "bench.h"

#include <fmt/format.h>
#include <sched.h>

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <memory>
#include <thread>
#include <utility>

#include "navlab/nn/gemm.h"
#include "navlab/random.h"

namespace navlab {

namespace {

using Clock = std::chrono::steady_clock;

double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

ParamSet Defaults(const LoadedPlugin& p) {
  return ResolveParams(p.descriptor->name, p.descriptor->params,
                       p.descriptor->presets, {});
}

// --- env ------------------------------------------------------------------

// Steps `env` (through `encoder` if non-null) with random actions for about
// `seconds`, timing batches of steps so the clock is read rarely.
BenchResult BenchEnv(Environment& env, ObservationEncoder* encoder,
                     const std::string& name, double seconds) {
  // Actions drawn up front: the benchmark times the environment, not the RNG.
  Rng rng(1);
  std::vector<int> actions(4096);
  for (int& a : actions) {
    a = static_cast<int>(
        rng.UniformInt(static_cast<uint64_t>(env.spec().num_actions)));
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
  // a short budget (tests) gets short batches
  const int64_t batch = seconds < 0.1 ? 1000 : 100000;
  run(std::min<int64_t>(10000, batch));  // warm-up
  steps = 0;
  const auto start = Clock::now();
  double elapsed = 0.0;
  while (elapsed < seconds) {
    run(batch);
    elapsed = Seconds(start, Clock::now());
  }
  BenchResult b;
  b.name = name;
  b.phase = "env";
  b.unit = "steps/s";
  b.ops = steps;
  b.rate = static_cast<double>(steps) / elapsed;
  b.ns_per_op = 1e9 * elapsed / static_cast<double>(steps);
  return b;
}

// --- agents ---------------------------------------------------------------

// The peer's model dimensions (dtqn_torch.py): d 128, FFN 512, 2 blocks; the
// GRU has hidden size 128. Observation size and actions come from the spec.
constexpr int64_t kDModel = 128;
constexpr int64_t kFfn = 512;
constexpr int64_t kLayers = 2;

// Multiply-adds of one forward pass over B sequences of length L, exactly as
// the peer counts them (dtqn_fwd_macs, gru_fwd_macs): the attention products
// over the full L x L.
int64_t DtqnForwardMacs(int64_t b, int64_t l, int64_t obs, int64_t actions) {
  const int64_t tokens = b * l;
  const int64_t per_layer = tokens * (kDModel * 3 * kDModel +
                                      kDModel * kDModel + 2 * kDModel * kFfn) +
                            2 * b * l * l * kDModel;
  return tokens * obs * kDModel + kLayers * per_layer +
         tokens * kDModel * actions;
}

int64_t GruForwardMacs(int64_t b, int64_t l, int64_t obs, int64_t actions) {
  return b * l *
         (obs * kDModel + 2 * kDModel * 3 * kDModel + kDModel * actions);
}

// One training step: online forward (2 FLOP per MAC), backward (twice the
// forward), target forward (the peer's train_flops).
int64_t TrainFlops(int64_t forward_macs) {
  return 2 * forward_macs * (1 + 2 + 1);
}

// An agent plugin the train and act phases time. Only its registered name,
// its declared parameters and the Agent interface are used.
struct AgentBench {
  std::string plugin;
  std::string model;  // the peer's record name
  // Parameters besides the common ones (preset, context_length, ...).
  std::map<std::string, ParamValue> params;
  // Acting is one step of a carried recurrent state (timed once, L = 1)
  // rather than a forward pass over a window of L observations.
  bool carried = false;
  int64_t (*forward_macs)(int64_t, int64_t, int64_t, int64_t) = nullptr;
};

const std::vector<AgentBench>& AgentBenches() {
  static const auto* agents = new std::vector<AgentBench>{
      {"dtqn", "dtqn", {}, false, DtqnForwardMacs},
      {"drqn",
       "gru",
       {{"cell", std::string("gru")}, {"acting", std::string("carried")}},
       true,
       GruForwardMacs},
  };
  return *agents;
}

// The observation layout of the paper's maze (12 sight lines: a distance and
// a colour id each; 24 values) and its 4 actions, without the maze: the agent
// benchmarks need no environment plugin.
EnvSpec SyntheticSpec() {
  EnvSpec spec;
  spec.name = "bench";
  for (int i = 0; i < 12; ++i) {
    ObservationElement d;
    d.name = fmt::format("d{}", i);
    d.low = 0.0;
    d.high = 1.0;
    ObservationElement c;
    c.name = fmt::format("c{}", i);
    c.kind = ObservationElement::Kind::kCategorical;
    c.low = 0.0;
    c.high = 4.0;
    c.num_categories = 5;
    spec.observation.elements.push_back(d);
    spec.observation.elements.push_back(c);
  }
  spec.num_actions = 4;
  spec.action_names = {"a0", "a1", "a2", "a3"};
  spec.max_episode_steps = 1000;
  return spec;
}

// Drives an agent as the runner does (BeginEpisode, Act, Observe, ...,
// EndEpisode) on a fixed-seed synthetic stream like the peer's batches:
// distances uniform in [0, 1), colour ids in {0..4}, reward 1 with
// probability 0.05, an episode ending with probability `end_probability`
// per step (terminated) or at the spec's step limit (truncated).
class AgentDriver {
 public:
  AgentDriver(Agent& agent, const EnvSpec& spec, double end_probability)
      : agent_(agent),
        spec_(spec),
        end_probability_(end_probability),
        rng_(DeriveSeed(1, "bench.stream")),
        obs_(static_cast<size_t>(spec.observation.size())),
        next_(obs_.size()) {
    const auto names = agent_.MetricNames();
    const auto it = std::find(names.begin(), names.end(), "updates");
    if (it != names.end())
      updates_index_ = static_cast<int>(it - names.begin());
    metrics_.resize(names.size());
    Fill(obs_);
  }

  struct Times {
    double act = 0.0;      // seconds in Act
    double observe = 0.0;  // seconds in Observe
  };

  Times Step() {
    if (!in_episode_) {
      agent_.BeginEpisode(episode_);
      in_episode_ = true;
      episode_steps_ = 0;
    }
    Times t;
    const auto t0 = Clock::now();
    const int action = agent_.Act(obs_, info_);
    t.act = Seconds(t0, Clock::now());
    Fill(next_);
    Transition tr;
    tr.observation = obs_;
    tr.action = action;
    tr.reward = rng_.Uniform() < 0.05 ? 1.0 : 0.0;
    tr.next_observation = next_;
    tr.terminated = rng_.Uniform() < end_probability_;
    tr.truncated =
        !tr.terminated && ++episode_steps_ >= spec_.max_episode_steps;
    tr.next_info = &info_;
    const auto t1 = Clock::now();
    agent_.Observe(tr);
    t.observe = Seconds(t1, Clock::now());
    if (tr.terminated || tr.truncated) {
      EndEpisode();
      Fill(obs_);  // the next episode's reset observation
    } else {
      std::swap(obs_, next_);
    }
    return t;
  }

  // Ends the open episode, if any.
  void Finish() {
    if (in_episode_) EndEpisode();
  }

  // Training steps the agent reported (its "updates" metric) over the
  // finished episodes, or -1 if it reports none.
  int64_t updates() const { return updates_index_ < 0 ? -1 : updates_; }

 private:
  void Fill(std::vector<float>& o) {
    for (size_t i = 0; i < o.size(); i += 2) {
      o[i] = rng_.UniformFloat();
      if (i + 1 < o.size()) o[i + 1] = static_cast<float>(rng_.UniformInt(5));
    }
  }

  void EndEpisode() {
    agent_.EndEpisode();
    in_episode_ = false;
    ++episode_;
    if (updates_index_ >= 0) {
      agent_.Metrics(metrics_);
      const double u = metrics_[static_cast<size_t>(updates_index_)];
      if (std::isfinite(u)) updates_ += static_cast<int64_t>(u);
    }
  }

  Agent& agent_;
  const EnvSpec& spec_;
  double end_probability_;
  Rng rng_;
  std::vector<float> obs_, next_;
  StepInfo info_;
  std::vector<double> metrics_;
  int updates_index_ = -1;
  int64_t updates_ = 0;
  int episode_ = 0;
  int episode_steps_ = 0;
  bool in_episode_ = false;
};

// Median (mean of the middle two for an even count), min and mean, in ms.
void Summarise(std::vector<double> seconds, BenchResult& r) {
  std::sort(seconds.begin(), seconds.end());
  const size_t n = seconds.size();
  const double median =
      n % 2 == 1 ? seconds[n / 2] : 0.5 * (seconds[n / 2 - 1] + seconds[n / 2]);
  double sum = 0.0;
  for (double s : seconds) sum += s;
  r.median_ms = 1e3 * median;
  r.min_ms = 1e3 * seconds.front();
  r.mean_ms = 1e3 * sum / static_cast<double>(n);
  r.reps = static_cast<int>(n);
}

int MinReplay(int length) { return std::max(300, 2 * length); }

std::shared_ptr<Agent> MakeBenchAgent(const Registry& registry,
                                      const AgentBench& bench, int length,
                                      int batch, const BenchOptions& options,
                                      const EnvSpec& spec) {
  const SourceLocation where{"navlab bench", 0, 0};
  std::map<std::string, UserValue> user = {
      {"preset", {std::string("paper-code"), where}},
      {"context_length", {int64_t{length}, where}},
      {"batch_size", {int64_t{batch}, where}},
      {"train_every", {int64_t{1}, where}},
      {"min_replay", {int64_t{MinReplay(length)}, where}},
      // no target copy while timing
      {"target_update_every", {int64_t{1'000'000'000}, where}},
      // the PyTorch peer's target network runs in eval mode (no dropout)
      {"dropout_target", {false, where}},
  };
  // only when asked for: an agent without the parameter still runs in fp32
  if (options.precision != "fp32") user["precision"] = {options.precision, where};
  for (const auto& [k, v] : bench.params) user[k] = {v, where};
  const ParamSet params = ResolvePluginParams(registry, bench.plugin,
                                              PluginKind::kAgent, user, where);
  AgentContext context;
  context.observation = spec.observation;
  context.env = &spec;
  context.seed = 0;
  context.exploration_seed = DeriveSeed(0, "exploration");
  context.num_threads = options.threads;
  return registry.MakeAgent(bench.plugin, params, context);
}

BenchResult BenchTrain(const Registry& registry, const AgentBench& bench,
                       const EnvSpec& spec, int length,
                       const BenchOptions& options, const std::string& name) {
  const int batch = options.batch_size;
  auto agent = MakeBenchAgent(registry, bench, length, batch, options, spec);
  AgentDriver driver(*agent, spec, 0.02);
  // the pre-fill (random actions, no learning), a few steps past it, then
  // the warm-up: every Observe from here on is one training step
  const int prefill = MinReplay(length) + 8;
  for (int i = 0; i < prefill + options.warmup; ++i) driver.Step();
  std::vector<double> times;
  times.reserve(static_cast<size_t>(options.reps));
  for (int i = 0; i < options.reps; ++i) times.push_back(driver.Step().observe);
  driver.Finish();
  const int64_t expected = options.warmup + options.reps;
  if (driver.updates() >= 0 && driver.updates() < expected) {
    throw Error(fmt::format(
        "navlab bench: agent {} made {} training steps in {} Observe calls "
        "after its pre-fill (train_every = 1 should give one per call); the "
        "timing would not be of a training step",
        bench.plugin, driver.updates(), expected));
  }
  BenchResult r;
  r.name = name;
  r.phase = "train";
  r.plugin = bench.plugin;
  r.model = bench.model;
  r.batch = batch;
  r.length = length;
  Summarise(std::move(times), r);
  r.flops = TrainFlops(bench.forward_macs(
      batch, length, spec.observation.size(), spec.num_actions));
  return r;
}

// Greedy acting: a fresh agent in Mode::kEval, one long episode (so the
// window stays full), the time of each Act after the warm-up.
BenchResult BenchAct(const Registry& registry, const AgentBench& bench,
                     const EnvSpec& spec, int length,
                     const BenchOptions& options, const std::string& name) {
  auto agent =
      MakeBenchAgent(registry, bench, length, options.batch_size, options, spec);
  agent->SetMode(Agent::Mode::kEval);
  AgentDriver driver(*agent, spec, 0.0);
  const int warmup = length + 10 * options.warmup;  // fills the window first
  const int reps = 10 * options.reps;
  for (int i = 0; i < warmup; ++i) driver.Step();
  std::vector<double> times;
  times.reserve(static_cast<size_t>(reps));
  for (int i = 0; i < reps; ++i) times.push_back(driver.Step().act);
  driver.Finish();
  BenchResult r;
  r.name = name;
  r.phase = "act";
  r.plugin = bench.plugin;
  r.model = bench.model;
  r.batch = 1;
  r.length = bench.carried ? 1 : length;
  Summarise(std::move(times), r);
  r.flops = 2 * bench.forward_macs(1, r.length, spec.observation.size(),
                                   spec.num_actions);
  return r;
}

std::string JsonString(const std::string& s) {
  std::string out = "\"";
  for (const char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += fmt::format("\\u{:04x}", static_cast<int>(c));
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

// The core's fp32 FMA throughput: kChains independent chains of packet FMAs
// (more than latency x units, so the FMA units never wait), in Eigen's
// widest packet for this build. What the GFLOP/s of the other benchmarks are
// a fraction of.
BenchResult BenchPeak(const BenchOptions& options) {
  using Packet = Eigen::internal::packet_traits<float>::type;
  constexpr int kLanes = Eigen::internal::packet_traits<float>::size;
  constexpr int kChains = 16;
  constexpr int64_t kIterations = int64_t{1} << 20;
  const Packet a = Eigen::internal::pset1<Packet>(0.5f);
  const Packet b = Eigen::internal::pset1<Packet>(0.5f);
  auto run = [&] {
    Packet acc[kChains];
    for (int k = 0; k < kChains; ++k) {
      acc[k] = Eigen::internal::pset1<Packet>(static_cast<float>(k));
    }
    for (int64_t i = 0; i < kIterations; ++i) {
      for (int k = 0; k < kChains; ++k) acc[k] = Eigen::internal::pmadd(acc[k], a, b);
    }
    Packet sum = acc[0];
    for (int k = 1; k < kChains; ++k) sum = Eigen::internal::padd(sum, acc[k]);
    return Eigen::internal::predux(sum);  // ~16: each chain tends to 1
  };
  volatile float sink = 0.0f;
  for (int i = 0; i < std::max(1, options.warmup); ++i) sink = sink + run();
  std::vector<double> ms;
  const int reps = std::max(3, options.reps);
  for (int i = 0; i < reps; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    sink = sink + run();
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0)
                     .count());
  }
  BenchResult r;
  r.name = fmt::format("peak fp32 fma ({} lanes)", kLanes);
  r.phase = "peak";
  r.reps = reps;
  std::sort(ms.begin(), ms.end());
  r.median_ms = ms[ms.size() / 2];
  r.min_ms = ms.front();
  double total = 0.0;
  for (double m : ms) total += m;
  r.mean_ms = total / static_cast<double>(ms.size());
  r.flops = 2 * kIterations * kChains * kLanes;
  return r;
}

double GflopsPerSecond(const BenchResult& r) {
  return r.flops > 0 && r.median_ms > 0
             ? static_cast<double>(r.flops) / (r.median_ms * 1e-3) / 1e9
             : 0.0;
}

}  // namespace

const std::vector<std::string>& BenchPhases() {
  static const auto* phases =
      new std::vector<std::string>{"peak", "env", "train", "act"};
  return *phases;
}

const std::vector<std::string>& BenchAgents() {
  static const auto* names = [] {
    auto* v = new std::vector<std::string>;
    for (const auto& a : AgentBenches()) v->push_back(a.plugin);
    return v;
  }();
  return *names;
}

std::vector<BenchResult> RunBenchmarks(const Registry& registry,
                                       const BenchOptions& options) {
  auto phase = [&](const std::string& p) {
    return options.phases.empty() ||
           std::find(options.phases.begin(), options.phases.end(), p) !=
               options.phases.end();
  };
  auto selected = [&](const std::string& name) {
    return name.find(options.filter) != std::string::npos;
  };
  std::vector<BenchResult> out;
  auto add = [&](BenchResult r) {
    if (options.progress) options.progress(r);
    out.push_back(std::move(r));
  };

  if (phase("peak") && selected("peak")) add(BenchPeak(options));

  if (phase("env")) {
    for (const auto* env_plugin : registry.List(PluginKind::kEnv)) {
      const std::string env_name = env_plugin->descriptor->name;
      std::shared_ptr<Environment> env;  // made only if a benchmark needs it
      auto make_env = [&] {
        if (!env)
          env =
              registry.MakeEnv(env_name, Defaults(*env_plugin), EnvContext{0});
        return env;
      };
      if (selected("env " + env_name)) {
        add(BenchEnv(*make_env(), nullptr, "env " + env_name, options.seconds));
      }
      for (const auto* enc_plugin : registry.List(PluginKind::kEncoder)) {
        const std::string name =
            fmt::format("env {} + {}", env_name, enc_plugin->descriptor->name);
        if (!selected(name)) continue;
        make_env();
        EncoderContext context{env->spec().observation, &env->spec()};
        auto encoder = registry.MakeEncoder(enc_plugin->descriptor->name,
                                            Defaults(*enc_plugin), context);
        add(BenchEnv(*env, encoder.get(), name, options.seconds));
      }
    }
  }

  const EnvSpec spec = SyntheticSpec();
  for (const AgentBench& bench : AgentBenches()) {
    const LoadedPlugin* plugin = registry.Find(bench.plugin);
    if (plugin == nullptr || plugin->descriptor->kind != PluginKind::kAgent)
      continue;
    if (phase("train")) {
      for (const int length : options.lengths) {
        const std::string name = fmt::format("train {} B={} L={}", bench.plugin,
                                             options.batch_size, length);
        if (selected(name))
          add(BenchTrain(registry, bench, spec, length, options, name));
      }
    }
    if (phase("act") && !options.lengths.empty()) {
      if (bench.carried) {
        // independent of L: timed once, with the first length's agent
        const std::string name = fmt::format("act {} carried", bench.plugin);
        if (selected(name)) {
          add(BenchAct(registry, bench, spec, options.lengths.front(), options,
                       name));
        }
      } else {
        for (const int length : options.lengths) {
          const std::string name =
              fmt::format("act {} L={}", bench.plugin, length);
          if (selected(name))
            add(BenchAct(registry, bench, spec, length, options, name));
        }
      }
    }
  }
  return out;
}

BenchMachine DescribeMachine() {
  BenchMachine m;
  std::ifstream cpuinfo("/proc/cpuinfo");
  for (std::string line; std::getline(cpuinfo, line);) {
    if (line.rfind("model name", 0) == 0) {
      const size_t colon = line.find(':');
      const size_t start = colon == std::string::npos
                               ? colon
                               : line.find_first_not_of(" \t", colon + 1);
      if (start != std::string::npos) m.cpu = line.substr(start);
      break;
    }
  }
  if (m.cpu.empty()) m.cpu = "unknown";
  m.cpus = static_cast<int>(std::thread::hardware_concurrency());
  cpu_set_t set;
  m.cpus_allowed =
      sched_getaffinity(0, sizeof(set), &set) == 0 ? CPU_COUNT(&set) : m.cpus;

#if defined(__clang__)
  m.compiler = "clang " __clang_version__;
#elif defined(__GNUC__)
  m.compiler = "gcc " __VERSION__;
#else
  m.compiler = "unknown";
#endif

  // The binary knows its CMAKE_BUILD_TYPE only if the build passes it in;
  // otherwise the compiler macros tell optimised from not.
#if defined(NAVLAB_BUILD_TYPE)
  m.build_type = NAVLAB_BUILD_TYPE;
#elif defined(__OPTIMIZE__) && defined(NDEBUG)
  m.build_type = "optimized, NDEBUG (Release or RelWithDebInfo)";
#elif defined(__OPTIMIZE__)
  m.build_type = "optimized, assertions on";
#else
  m.build_type = "unoptimized (Debug)";
#endif

  std::vector<std::string> flags;
#if defined(NAVLAB_CXX_FLAGS)
  flags.push_back(NAVLAB_CXX_FLAGS);
#endif
#if defined(__AVX512F__)
  flags.push_back("avx512f");
#elif defined(__AVX2__)
  flags.push_back("avx2");
#elif defined(__AVX__)
  flags.push_back("avx");
#else
  flags.push_back("sse");
#endif
#if defined(__FMA__)
  flags.push_back("fma");
#endif
#if defined(__FAST_MATH__)
  flags.push_back("fast-math");
#else
  flags.push_back("no fast-math");
#endif
#if defined(__SANITIZE_ADDRESS__)
  flags.push_back("asan");
#endif
#if defined(_GLIBCXX_DEBUG)
  flags.push_back("glibcxx-debug");
#endif
  for (const auto& f : flags) m.flags += (m.flags.empty() ? "" : ", ") + f;
  m.eigen =
      fmt::format("{}.{}.{} ({}; max align {} bytes)", EIGEN_WORLD_VERSION,
                  EIGEN_MAJOR_VERSION, EIGEN_MINOR_VERSION,
                  Eigen::SimdInstructionSetsInUse(), EIGEN_MAX_ALIGN_BYTES);
  m.gemm = nn::GemmBackendDescription();
  return m;
}

std::string BenchTable(const std::vector<BenchResult>& results,
                       const BenchMachine& machine) {
  std::string out = fmt::format(
      "machine  {}, {} CPUs ({} usable); benchmarks run on one thread\n"
      "build    {}; {}; {}\n"
      "eigen    {}\n"
      "gemm     {}\n",
      machine.cpu, machine.cpus, machine.cpus_allowed, machine.build_type,
      machine.compiler, machine.flags, machine.eigen, machine.gemm);
  size_t width = 9;
  for (const auto& r : results) width = std::max(width, r.name.size());

  bool header = false;
  for (const auto& r : results) {
    if (r.phase != "env") continue;
    if (!header) {
      out += fmt::format("\n{:<{}}  {:>14}  {:>10}\n", "benchmark", width,
                         "rate", "ns/op");
      header = true;
    }
    out += fmt::format("{:<{}}  {:>8.2f} M {:<4}  {:>10.1f}\n", r.name, width,
                       r.rate / 1e6, r.unit == "steps/s" ? "st/s" : r.unit,
                       r.ns_per_op);
  }

  header = false;
  for (const auto& r : results) {
    if (r.phase == "env") continue;
    if (!header) {
      out += fmt::format("\n{:<{}}  {:>10}  {:>10}  {:>8}  {:>8}  {:>4}\n",
                         "benchmark", width, "median ms", "min ms", "GFLOP/s",
                         "MFLOP", "reps");
      header = true;
    }
    out +=
        fmt::format("{:<{}}  {:>10.4f}  {:>10.4f}  {:>8.1f}  {:>8.1f}  {:>4}\n",
                    r.name, width, r.median_ms, r.min_ms, GflopsPerSecond(r),
                    static_cast<double>(r.flops) / 1e6, r.reps);
  }
  if (header) {
    out +=
        "(MFLOP per step as the PyTorch peer counts them; GFLOP/s at the "
        "median)\n";
  }
  return out;
}

std::string BenchJson(const std::vector<BenchResult>& results,
                      const BenchMachine& machine) {
  std::string out = fmt::format(
      "{{\n"
      "  \"machine\": {{\"cpu\": {}, \"cpus\": {}, \"cpus_allowed\": {}}},\n"
      "  \"build\": {{\"compiler\": {}, \"build_type\": {}, \"flags\": {}, "
      "\"eigen\": {}, \"gemm\": {}}},\n"
      "  \"threads\": 1,\n"
      "  \"hardware_concurrency\": {},\n"
      "  \"results\": [\n",
      JsonString(machine.cpu), machine.cpus, machine.cpus_allowed,
      JsonString(machine.compiler), JsonString(machine.build_type),
      JsonString(machine.flags), JsonString(machine.eigen), JsonString(machine.gemm),
      machine.cpus);
  for (size_t i = 0; i < results.size(); ++i) {
    const auto& r = results[i];
    if (r.phase == "env") {
      out += fmt::format(
          "    {{\"name\": {}, \"phase\": \"env\", \"unit\": {}, \"rate\": "
          "{:.6g}, "
          "\"ns_per_op\": {:.6g}, \"ops\": {}}}",
          JsonString(r.name), JsonString(r.unit), r.rate, r.ns_per_op, r.ops);
    } else {
      out += fmt::format(
          "    {{\"name\": {}, \"phase\": {}, \"plugin\": {}, \"model\": {}, "
          "\"B\": {}, \"L\": {}, \"median_ms\": {:.6g}, \"min_ms\": {:.6g}, "
          "\"mean_ms\": {:.6g}, \"reps\": {}, \"flops\": {}, \"gflops\": "
          "{:.6g}}}",
          JsonString(r.name), JsonString(r.phase), JsonString(r.plugin),
          JsonString(r.model), r.batch, r.length, r.median_ms, r.min_ms,
          r.mean_ms, r.reps, r.flops, GflopsPerSecond(r));
    }
    out += i + 1 < results.size() ? ",\n" : "\n";
  }
  return out + "  ]\n}\n";
}

}  // namespace navlab
