#include "run_summary.h"

#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <boost/math/distributions/students_t.hpp>
#include <charconv>
#include <map>
#include <numeric>
#include <optional>

#include "csv_reader.h"
#include "navlab/error.h"
#include "run_folder.h"

namespace navlab {

namespace fs = std::filesystem;

double StudentT975(int degrees_of_freedom) {
  if (degrees_of_freedom < 1) {
    throw Error(fmt::format("Student t with {} degrees of freedom",
                            degrees_of_freedom));
  }
  const boost::math::students_t t(static_cast<double>(degrees_of_freedom));
  return boost::math::quantile(t, 0.975);
}

MeanInterval MeanWithInterval(std::span<const double> values) {
  MeanInterval m;
  m.n = static_cast<int>(values.size());
  if (values.empty()) return m;
  m.mean = std::accumulate(values.begin(), values.end(), 0.0) /
           static_cast<double>(values.size());
  if (values.size() < 2) return m;
  double squares = 0.0;
  for (double v : values) squares += (v - m.mean) * (v - m.mean);
  const double sd = std::sqrt(squares / static_cast<double>(values.size() - 1));
  m.half_width =
      StudentT975(m.n - 1) * sd / std::sqrt(static_cast<double>(m.n));
  return m;
}

std::vector<std::string> PlatformKeys(
    const std::vector<std::string>& sweep_keys) {
  std::vector<std::string> keys;
  for (const std::string& k : sweep_keys) {
    if (k.find("platform") != std::string::npos) keys.push_back(k);
  }
  return keys;
}

namespace {

struct PhaseInfo {
  std::string name;
  bool learns = true;
};

// The trial's protocol from its resolved.toml: one "main" phase that learns
// when it has no [[phase]].
std::vector<PhaseInfo> ReadPhases(const fs::path& file) {
  toml::table table;
  try {
    table = toml::parse_file(file.string());
  } catch (const toml::parse_error& e) {
    throw Error(fmt::format("{}:{}: {}", file.string(), e.source().begin.line,
                            e.description()));
  }
  std::vector<PhaseInfo> phases;
  if (const toml::array* list = table["phase"].as_array()) {
    for (const toml::node& node : *list) {
      const toml::table* phase = node.as_table();
      if (!phase) continue;
      PhaseInfo p;
      p.name = (*phase)["name"].value_or(std::string());
      p.learns = (*phase)["learn"].value_or(true) &&
                 !(*phase)["greedy"].value_or(false);
      phases.push_back(std::move(p));
    }
  }
  if (phases.empty()) phases.push_back({"main", true});
  return phases;
}

// A number of episodes.csv; NaN for "NaN", an empty or unreadable field.
double Number(const std::string& text) {
  double v = NAN;
  const char* end = text.data() + text.size();
  const auto [ptr, ec] = std::from_chars(text.data(), end, v);
  return ec == std::errc() && ptr == end ? v : NAN;
}

// The finite values' mean; NaN when there are none.
std::optional<double> FiniteMean(const std::vector<double>& values) {
  double sum = 0.0;
  int n = 0;
  for (double v : values) {
    if (std::isfinite(v)) {
      sum += v;
      ++n;
    }
  }
  if (n == 0) return std::nullopt;
  return sum / n;
}

struct TrialValues {
  std::optional<double> success, latency, probe_share;
  std::string learning_phase, probe_phase;
};

TrialValues ReadTrial(const fs::path& dir, int last_episodes) {
  const std::vector<PhaseInfo> phases = ReadPhases(dir / "resolved.toml");
  TrialValues t;
  for (const PhaseInfo& p : phases) {
    (p.learns ? t.learning_phase : t.probe_phase) = p.name;
  }
  CsvReader reader(dir / "episodes.csv");
  const CsvColumns columns(reader, "episodes.csv is written by `navlab run`");
  const size_t phase = columns.Require("phase");
  const size_t success = columns.Require("success");
  const std::optional<size_t> latency = columns.Find("latency");
  const std::optional<size_t> share = columns.Find("target_quadrant_share");
  std::vector<double> successes, latencies, shares;
  std::vector<std::string> f;
  while (reader.Next(f)) {
    if (IsBlankRecord(f)) continue;
    columns.Check(reader, f);
    if (!t.learning_phase.empty() && f[phase] == t.learning_phase) {
      successes.push_back(Number(f[success]));
      latencies.push_back(latency ? Number(f[*latency]) : NAN);
    } else if (!t.probe_phase.empty() && f[phase] == t.probe_phase) {
      shares.push_back(share ? Number(f[*share]) : NAN);
    }
  }
  // the last episodes of the phase (a row per episode, in order)
  const size_t keep =
      std::min(successes.size(), static_cast<size_t>(last_episodes));
  successes.erase(successes.begin(), successes.end() - static_cast<long>(keep));
  latencies.erase(latencies.begin(), latencies.end() - static_cast<long>(keep));
  t.success = FiniteMean(successes);
  t.latency = FiniteMean(latencies);
  t.probe_share = FiniteMean(shares);
  return t;
}

void AddName(std::vector<std::string>& names, const std::string& name) {
  if (!name.empty() &&
      std::find(names.begin(), names.end(), name) == names.end()) {
    names.push_back(name);
  }
}

}  // namespace

RunSummary SummarizeRun(const fs::path& run_dir, int last_episodes) {
  namespace rf = run_folder;
  const TrialsCsv trials = ReadTrialsCsv(run_dir / "trials.csv");
  RunSummary s;
  s.last_episodes = last_episodes;
  const bool variants =
      std::any_of(trials.rows.begin(), trials.rows.end(),
                  [](const TrialRow& r) { return !r.variant.empty(); });
  s.label_columns.push_back(variants ? "variant" : "agent");
  const std::vector<std::string> platform = PlatformKeys(trials.sweep_keys);
  if (platform.size() == 1) {
    s.platform_key = platform.front();
  } else if (platform.size() > 1) {
    s.platform_candidates = platform;
  }
  std::vector<size_t> split;  // indices of the sweep keys that split groups
  for (size_t i = 0; i < trials.sweep_keys.size(); ++i) {
    if (trials.sweep_keys[i] == s.platform_key) continue;
    split.push_back(i);
    s.label_columns.push_back(trials.sweep_keys[i]);
  }
  struct Values {
    std::vector<double> success, latency, probe_share;
  };
  std::map<std::vector<std::string>, size_t> index;
  std::vector<Values> values;
  for (const TrialRow& row : trials.rows) {
    std::vector<std::string> labels = {variants ? row.variant : row.agent};
    for (size_t i : split) labels.push_back(row.sweep[i]);
    auto [it, added] = index.emplace(labels, s.groups.size());
    if (added) {
      s.groups.push_back({});
      s.groups.back().labels = labels;
      values.emplace_back();
    }
    SummaryGroup& group = s.groups[it->second];
    Values& v = values[it->second];
    ++group.trials;
    ++s.trials;
    const fs::path dir = run_dir / row.id;
    const rf::TrialStatus status = rf::ReadTrialStatus(dir);
    switch (status.state) {
      case rf::TrialStatus::State::kComplete:
        break;
      case rf::TrialStatus::State::kPartial:
        ++s.partial;
        continue;
      case rf::TrialStatus::State::kFailed:
        ++s.failed;
        continue;
      case rf::TrialStatus::State::kNotStarted:
        ++s.not_started;
        continue;
    }
    ++group.complete;
    ++s.complete;
    const TrialValues t = ReadTrial(dir, last_episodes);
    if (t.success) v.success.push_back(*t.success);
    if (t.latency) v.latency.push_back(*t.latency);
    if (t.probe_share) v.probe_share.push_back(*t.probe_share);
    if (t.success || t.latency) AddName(s.learning_phases, t.learning_phase);
    if (t.probe_share) AddName(s.probe_phases, t.probe_phase);
  }
  for (size_t g = 0; g < s.groups.size(); ++g) {
    s.groups[g].success = MeanWithInterval(values[g].success);
    s.groups[g].latency = MeanWithInterval(values[g].latency);
    s.groups[g].probe_share = MeanWithInterval(values[g].probe_share);
  }
  return s;
}

namespace {

// "a", "a" and "b", "a, b and c"; each quoted.
std::string QuotedNames(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) {
    if (i > 0) out += i + 1 == names.size() ? " and " : ", ";
    out += "\"" + names[i] + "\"";
  }
  return out;
}

// One numeric column: each row's mean and half-width, aligned on " +- ".
struct NumberColumn {
  std::string title;
  std::vector<std::string> means, widths;

  NumberColumn(std::string t, const std::vector<MeanInterval>& cells,
               int decimals)
      : title(std::move(t)) {
    for (const MeanInterval& m : cells) {
      means.push_back(std::isfinite(m.mean)
                          ? fmt::format("{:.{}f}", m.mean, decimals)
                          : "-");
      widths.push_back(std::isfinite(m.half_width)
                           ? fmt::format("{:.{}f}", m.half_width, decimals)
                           : "");
    }
  }
  size_t MeanWidth() const {
    size_t w = 0;
    for (const auto& m : means) w = std::max(w, m.size());
    return w;
  }
  size_t HalfWidth() const {
    size_t w = 0;
    for (const auto& h : widths) w = std::max(w, h.size());
    return w;
  }
  std::string Cell(size_t row) const {
    const size_t hw = HalfWidth();
    std::string cell = fmt::format("{:>{}}", means[row], MeanWidth());
    if (hw > 0) {
      cell += widths[row].empty() ? std::string(hw + 4, ' ')
                                  : fmt::format(" +- {:>{}}", widths[row], hw);
    }
    return cell;
  }
  size_t Width() const {
    const size_t hw = HalfWidth();
    return std::max(title.size(), MeanWidth() + (hw > 0 ? hw + 4 : 0));
  }
};

}  // namespace

std::string FormatRunSummary(const RunSummary& s) {
  std::string out =
      fmt::format("summary: {} of {} trial(s) complete", s.complete, s.trials);
  const int missing = s.trials - s.complete;
  if (missing > 0) {
    std::vector<std::string> why;
    if (s.failed > 0) why.push_back(fmt::format("{} failed", s.failed));
    if (s.partial > 0) why.push_back(fmt::format("{} partial", s.partial));
    if (s.not_started > 0)
      why.push_back(fmt::format("{} not started", s.not_started));
    std::string reasons;
    for (size_t i = 0; i < why.size(); ++i)
      reasons += (i > 0 ? ", " : "") + why[i];
    out +=
        fmt::format(", {} missing ({}): the rows are over the complete trials",
                    missing, reasons);
  }
  out += "\n";
  if (s.complete == 0) return out;
  out +=
      "  mean +- half-width of the 95% Student t interval over a row's "
      "trials\n";
  const std::string learning =
      s.learning_phases.size() == 1
          ? "phase " + QuotedNames(s.learning_phases)
          : "the last learning phase (" + QuotedNames(s.learning_phases) + ")";
  if (!s.learning_phases.empty()) {
    out += fmt::format(
        "  success, latency (steps): each trial's last {} episodes of {}\n",
        s.last_episodes, learning);
  }
  const bool probe = !s.probe_phases.empty();
  if (probe) {
    out += fmt::format(
        "  target quadrant: share of the time in it over each trial's "
        "episodes of {}{}\n",
        s.probe_phases.size() == 1 ? "phase " : "the last non-learning phase: ",
        QuotedNames(s.probe_phases));
  }
  if (!s.platform_key.empty()) {
    out += "  pooled with the seeds: the platforms, " + s.platform_key + "\n";
  } else if (!s.platform_candidates.empty()) {
    std::string keys;
    for (size_t i = 0; i < s.platform_candidates.size(); ++i) {
      keys += (i > 0 ? ", " : "") + s.platform_candidates[i];
    }
    out += "  several sweep keys name a platform (" + keys +
           "): none is pooled (navlab report needs --platform-key)\n";
  }

  // the table: labels left-aligned, numbers right-aligned
  std::vector<MeanInterval> success, latency, share;
  std::vector<std::string> counts;
  for (const SummaryGroup& g : s.groups) {
    success.push_back(g.success);
    latency.push_back(g.latency);
    share.push_back(g.probe_share);
    counts.push_back(g.complete == g.trials
                         ? fmt::format("{}", g.trials)
                         : fmt::format("{}/{}", g.complete, g.trials));
  }
  std::vector<NumberColumn> numbers = {NumberColumn("success", success, 3),
                                       NumberColumn("latency", latency, 1)};
  if (probe) numbers.emplace_back("target quadrant", share, 3);
  std::vector<size_t> label_widths;
  for (size_t c = 0; c < s.label_columns.size(); ++c) {
    size_t w = s.label_columns[c].size();
    for (const SummaryGroup& g : s.groups) w = std::max(w, g.labels[c].size());
    label_widths.push_back(w);
  }
  size_t count_width = 6;  // "trials"
  for (const auto& c : counts) count_width = std::max(count_width, c.size());

  auto line = [&](const std::vector<std::string>& labels,
                  const std::string& count,
                  const std::vector<std::string>& cells) {
    std::string l;
    for (size_t c = 0; c < labels.size(); ++c) {
      l += fmt::format("{:<{}}  ", labels[c], label_widths[c]);
    }
    l += fmt::format("{:>{}}", count, count_width);
    for (size_t c = 0; c < cells.size(); ++c) {
      l += fmt::format("  {:>{}}", cells[c], numbers[c].Width());
    }
    while (!l.empty() && l.back() == ' ') l.pop_back();
    return l + "\n";
  };
  std::vector<std::string> titles;
  for (const auto& n : numbers) titles.push_back(n.title);
  out += line(s.label_columns, "trials", titles);
  for (size_t r = 0; r < s.groups.size(); ++r) {
    std::vector<std::string> cells;
    for (const auto& n : numbers) cells.push_back(n.Cell(r));
    out += line(s.groups[r].labels, counts[r], cells);
  }
  return out;
}

}  // namespace navlab
