// What the runner writes: resolved.toml, the rows of episodes.csv and the
// CSV quoting they share.
#include <fmt/format.h>

#include "navlab/nn/gemm.h"
#include "runner.h"

namespace navlab {

namespace {

std::string Quoted(const std::string& s) { return FormatValue(ParamValue(s)); }

void AppendComponent(std::string& out, const std::string& header,
                     const ResolvedComponent& c) {
  out += fmt::format("\n{}\nplugin = {}\n", header, Quoted(c.plugin));
  for (const auto& [name, value] : c.params.values()) {
    out += fmt::format("{} = {}\n", name, FormatValue(value));
  }
}

}  // namespace

std::string ResolvedToml(const ResolvedTrial& trial) {
  const TrialConfig& t = trial.config;
  std::string out = fmt::format(
      "# Resolved configuration of trial \"{}\", written by navlab {}.\n"
      "# Every parameter is listed, defaults included; `navlab run` on this\n"
      "# file reruns exactly this trial.\n"
      "# GEMM backend: {} (results are identical bit for bit on the same\n"
      "# build and backend; NAVLAB_GEMM selects it).\n",
      t.id, NAVLAB_VERSION, nn::GemmBackendName(nn::ActiveGemmBackend()));
  if (!t.variant.empty()) out += fmt::format("# variant: {}\n", t.variant);
  for (const auto& [key, value] : t.sweep_point) {
    out += fmt::format("# sweep: {} = {}\n", key, FormatValue(value));
  }
  return out + "\n" + ResolvedTomlTables(trial);
}

std::string ResolvedTomlTables(const ResolvedTrial& trial) {
  const TrialConfig& t = trial.config;
  std::string out = "[experiment]\n";
  out += fmt::format("name = {}\n", Quoted(t.experiment.name));
  if (!t.experiment.description.empty()) {
    out += fmt::format("description = {}\n", Quoted(t.experiment.description));
  }
  // A rerun goes to its own folder, never over the original experiment.
  std::string rerun = "runs/rerun/" + t.experiment.name + "/" + t.id;
  out += fmt::format("output = {}\n", Quoted(rerun));
  out += fmt::format("seeds = [{}]\n", t.seed);
  out += fmt::format("episodes = {}\n", t.experiment.episodes);
  out += fmt::format("trajectory_every = {}\n", t.experiment.trajectory_every);
  out += fmt::format("checkpoint_every = {}\n", t.experiment.checkpoint_every);
  AppendComponent(out, "[env]", trial.env);
  for (const auto& e : trial.encoders) AppendComponent(out, "[[encoder]]", e);
  AppendComponent(out, "[agent]", trial.agent);
  for (const PhaseConfig& p : t.phases) {
    out += fmt::format("\n[[phase]]\nname = {}\nepisodes = {}\n", Quoted(p.name),
                       p.episodes);
    if (!p.learn) out += "learn = false\n";
    if (p.greedy) out += "greedy = true\n";
    if (p.trajectory_every >= 0) {
      out += fmt::format("trajectory_every = {}\n", p.trajectory_every);
    }
    for (const auto& [key, value] : p.env) {
      out += fmt::format("env.{} = {}\n", key, FormatValue(value.value));
    }
    for (const auto& [key, value] : p.agent) {
      out += fmt::format("agent.{} = {}\n", key, FormatValue(value.value));
    }
  }
  return out;
}

std::string ArenaToml(const EnvSpec& spec, const measures::Disc& platform) {
  const ArenaGeometry& a = spec.arena;
  return fmt::format(
      "\n# Written by navlab for analysis and `navlab export`; ignored when "
      "this\n# file is loaded. radius: of the pool, or half the side of a "
      "square.\n"
      "[arena]\nshape = {}\ncentre = {}\nradius = {}\nstep_length = {}\n"
      "platform = {}\nplatform_radius = {}\n",
      Quoted(ShapeName(a.shape)),
      FormatValue(std::vector<double>{a.centre_x, a.centre_y}),
      FormatValue(a.radius), FormatValue(spec.step_length),
      FormatValue(std::vector<double>{platform.x, platform.y}),
      FormatValue(platform.radius));
}

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n\r") == std::string::npos) return s;
  std::string quoted = "\"";
  for (char c : s) quoted += c == '"' ? std::string("\"\"") : std::string(1, c);
  return quoted + "\"";
}

std::string EpisodesCsvHeader(const std::vector<std::string>& metric_names) {
  std::string out =
      "episode,phase,steps,return,success,terminated,truncated,collisions,"
      "path_length,platform_x,platform_y,platform_radius,platform_present";
  for (const auto& name : measures::MeasureColumns()) out += "," + name;
  for (const auto& name : metric_names) out += "," + name;
  return out + "\n";
}

std::string EpisodesCsvRow(const EpisodeStats& s) {
  std::string out = fmt::format(
      "{},{},{},{},{},{},{},{},{},{},{},{},{}", s.episode, CsvField(s.phase),
      s.steps, s.episode_return, s.success ? 1 : 0, s.terminated ? 1 : 0,
      s.truncated ? 1 : 0, s.collisions, s.path_length, s.platform.x,
      s.platform.y, s.platform.radius, s.platform.present ? 1 : 0);
  if (s.has_measures) {
    measures::AppendMeasureCsv(s.measures, out);
  } else {
    // no platform: every measure is missing
    for (size_t i = 0; i < measures::MeasureColumns().size(); ++i) out += ",NaN";
  }
  for (double v : s.agent_metrics) out += fmt::format(",{}", v);
  return out + "\n";
}

}  // namespace navlab
