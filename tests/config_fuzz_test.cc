// Fuzzing of the experiment loader and of validation: mutations of the
// repository's experiment files (experiments/**/*.toml), each loaded and
// validated in-process as `navlab validate` does it, without running a
// trial. Every input must either load or be refused with a ConfigError or a
// UsageError, never crash, throw anything else or take more than a bound.
//
// Deterministic: input k is made by an Rng seeded with DeriveSeed(seed,
// "fuzz", k). The CI run is short (kIterations); a longer one, from the build
// folder (docs/testing.md):
//
//   NAVLAB_FUZZ_ITERATIONS=100000 NAVLAB_FUZZ_SEED=7 bin/config_fuzz_test
//   NAVLAB_FUZZ_SEED=7 NAVLAB_FUZZ_FIRST=4711 NAVLAB_FUZZ_ITERATIONS=1
//       NAVLAB_FUZZ_KEEP=1 bin/config_fuzz_test    (input 4711 alone, kept
//       as input_4711.toml and .sets in the working folder)
//
// A failure prints the input's number and writes it (and its --set
// arguments) into the working folder, which the test names on stderr.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <vector>

#include "config.h"
#include "navlab/random.h"
#include "registry.h"
#include "validate.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using test_support::ReadFile;

#if defined(__SANITIZE_ADDRESS__)
// ASan + UBSan: resolving parameters (many small allocations) is 10-20
// times slower
constexpr double kSlowdown = 10.0;
#else
constexpr double kSlowdown = 1.0;
#endif

// The CI run (its time: docs/testing.md).
constexpr uint64_t kIterations = 2000;
// No input may take longer than this to load and validate, plus a share per
// trial group (variant and sweep point), each of which validation resolves
// against the plugins: work linear in the file and in the groups. The
// largest inputs below (100,000 array elements, 30,000 levels of nesting)
// fit; a quadratic or exponential path takes minutes.
constexpr double kSecondsPerInput = 10.0 * kSlowdown;
constexpr double kSecondsPerGroup = 0.002 * kSlowdown;
// Building a trial's objects costs up to a few tens of milliseconds (the
// paper's transformer): inputs are validated with their objects built one
// time in this many, when they have at most kBuildGroups groups; the others
// are resolved against the plugins only.
constexpr uint64_t kBuildEvery = 16;
constexpr size_t kBuildGroups = 64;

uint64_t EnvNumber(const char* name, uint64_t fallback) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  return std::strtoull(v, nullptr, 10);
}

void WriteFile(const fs::path& p, const std::string& text) {
  std::ofstream(p, std::ios::binary) << text;
}

// One input: a mutated file of the corpus and --set arguments.
struct Input {
  size_t file = 0;  // index into the corpus
  std::string text;
  std::vector<std::string> sets;
  std::vector<std::string> steps;  // what was done, for messages
};

class Mutator {
 public:
  Mutator(Rng& rng, const std::vector<std::string>& corpus,
          const std::vector<std::string>& names)
      : rng_(rng), corpus_(corpus), names_(names) {}

  void Mutate(Input& in) {
    // mostly one mutation, so that most inputs get past the parser
    const uint64_t r = rng_.UniformInt(10);
    const int count = r < 6 ? 1 : r < 9 ? 2 : 3;
    for (int k = 0; k < count; ++k) Step(in);
    if (rng_.UniformInt(4) == 0) in.sets.push_back(RandomSet());
  }

 private:
  uint64_t Below(uint64_t n) { return n == 0 ? 0 : rng_.UniformInt(n); }
  // Log-uniform in [1, max]: mostly small, sometimes huge.
  size_t Size(size_t max) {
    const double e = rng_.Uniform(0.0, std::log(static_cast<double>(max)));
    return std::max<size_t>(1, static_cast<size_t>(std::exp(e)));
  }
  char Interesting() {
    static const std::string chars =
        "[]{}\"'=.,#\n\\ -+0123456789eE_aZ\t\r\x7f\x80\xff";
    if (Below(4) == 0) return static_cast<char>(Below(256));
    return chars[Below(chars.size())];
  }
  // The offsets of the starts of the lines of `text`.
  static std::vector<size_t> LineStarts(const std::string& text) {
    std::vector<size_t> starts = {0};
    for (size_t i = 0; i < text.size(); ++i) {
      if (text[i] == '\n') starts.push_back(i + 1);
    }
    return starts;
  }
  size_t RandomLineStart(const std::string& text) {
    const auto starts = LineStarts(text);
    return starts[Below(starts.size())];
  }
  std::string Line(const std::string& text, size_t start) {
    const size_t end = text.find('\n', start);
    return text.substr(start, end == std::string::npos ? end : end - start + 1);
  }
  std::string Repeat(const std::string& s, size_t n) {
    std::string out;
    out.reserve(s.size() * n);
    for (size_t k = 0; k < n; ++k) out += s;
    return out;
  }
  std::string Number() {
    switch (Below(6)) {
      case 0:
        return std::to_string(Below(10));
      case 1:
        return "-" + std::to_string(Below(1000));
      case 2:
        return std::to_string(rng_.Uniform(-2.0, 12.0));
      case 3:
        return "1e308";
      case 4:
        return "nan";
      default:
        return std::to_string(rng_.Next());
    }
  }
  std::string HugeArray() {
    const size_t n = Size(100000);
    std::string out = "[";
    const int kind = static_cast<int>(Below(4));
    for (size_t k = 0; k < n; ++k) {
      if (k) out += ",";
      switch (kind) {
        case 0:
          out += std::to_string(k);
          break;  // distinct
        case 1:
          out += std::to_string(Below(n));
          break;  // repeats
        case 2:
          out += std::to_string(0.001 * static_cast<double>(k));
          break;
        default:
          out += "\"s" + std::to_string(k) + "\"";
          break;
      }
    }
    return out + "]";
  }
  std::string Insert(Input& in, const std::string& line) {
    const size_t at = RandomLineStart(in.text);
    in.text.insert(at, line);
    return std::to_string(at);
  }

  void Step(Input& in) {
    std::string& t = in.text;
    const uint64_t op = Below(15);
    std::string what;
    switch (op) {
      case 0: {  // byte flip
        if (t.empty()) break;
        const size_t at = Below(t.size());
        t[at] = Interesting();
        what = "flip@" + std::to_string(at);
        break;
      }
      case 1: {  // byte insertion
        const size_t at = Below(t.size() + 1);
        t.insert(t.begin() + static_cast<std::ptrdiff_t>(at), Interesting());
        what = "insert@" + std::to_string(at);
        break;
      }
      case 2: {  // deletion of a few bytes
        if (t.empty()) break;
        const size_t at = Below(t.size());
        const size_t n = std::min(t.size() - at, Size(64));
        t.erase(at, n);
        what = "delete@" + std::to_string(at) + "+" + std::to_string(n);
        break;
      }
      case 3: {  // deletion of a line
        const size_t at = RandomLineStart(t);
        t.erase(at, Line(t, at).size());
        what = "delete-line@" + std::to_string(at);
        break;
      }
      case 4: {  // duplication of a line, up to 1000 times or 4 MB
        const size_t at = RandomLineStart(t);
        std::string line = Line(t, at);
        if (line.empty() || line.back() != '\n') line += "\n";
        const size_t n = std::max<size_t>(
            1, std::min(Size(1000), (size_t{4} << 20) / line.size()));
        t.insert(at, Repeat(line, n));
        what = "duplicate-line@" + std::to_string(at) + "x" + std::to_string(n);
        break;
      }
      case 5: {  // a line swapped with another
        const size_t a = RandomLineStart(t);
        const std::string line = Line(t, a);
        t.erase(a, line.size());
        const size_t b = RandomLineStart(t);
        t.insert(b, line.empty() || line.back() == '\n' ? line : line + "\n");
        what = "move-line";
        break;
      }
      case 6: {  // a deep table header or array of tables
        const size_t depth = Size(30000);
        const bool array = Below(2) == 0;
        const std::string names[] = {"a", "agent", "\"q\"", "'l'", "env"};
        std::string header = array ? "[[" : "[";
        for (size_t k = 0; k < depth; ++k) {
          header += (k ? "." : "") + names[Below(5)];
        }
        header += array ? "]]\n" : "]\n";
        what = "deep-header" + std::to_string(depth) + "@" + Insert(in, header);
        break;
      }
      case 7: {  // a deep dotted key
        const size_t depth = Size(30000);
        std::string key = Below(2) ? "env" : "a";
        for (size_t k = 1; k < depth; ++k) key += Below(8) ? ".a" : " . \"b\"";
        what = "deep-key" + std::to_string(depth) + "@" +
               Insert(in, key + " = " + Number() + "\n");
        break;
      }
      case 8: {  // deep inline arrays and tables
        const size_t depth = Size(3000);
        std::string value;
        if (Below(2) == 0) {
          value = Repeat("[", depth) + Number() + Repeat("]", depth);
        } else {
          value = Repeat("{ a = ", depth) + Number() + Repeat(" }", depth);
        }
        what = "deep-inline" + std::to_string(depth) + "@" +
               Insert(in, "x = " + value + "\n");
        break;
      }
      case 9: {  // a huge array: seeds, a sweep, a parameter
        const std::string array = HugeArray();
        const char* keys[] = {"seeds", "\"env.platform_radius\"",
                              "\"agent.lr\"", "start_angles", "extends"};
        const std::string key = keys[Below(5)];
        what =
            "huge-array:" + key + "@" + Insert(in, key + " = " + array + "\n");
        break;
      }
      case 10: {  // a long name
        const size_t n = Size(2000);
        const std::string name(n, "xy_-.9"[Below(6)]);
        const std::string line =
            Below(2) ? "\n[[variant]]\nname = \"" + name + "\"\n"
                     : "name = \"" + name + "\"\n";
        what = "long-name" + std::to_string(n) + "@" + Insert(in, line);
        break;
      }
      case 11: {  // a line of another file
        const std::string& other = corpus_[Below(corpus_.size())];
        std::string line = Line(other, RandomLineStart(other));
        if (line.empty() || line.back() != '\n') line += "\n";
        what = "splice@" + Insert(in, line);
        break;
      }
      case 12: {  // extends: another file, itself, nothing, a folder
        const std::string targets[] = {
            names_[Below(names_.size())], names_[in.file], "missing.toml", ".",
            "../examples/base.toml",      "/dev/null"};
        const std::string target = targets[Below(6)];
        std::string value = "\"" + target + "\"";
        if (Below(3) == 0) value = "[" + value + ", " + value + "]";
        t.insert(0, "extends = " + value + "\n");
        what = "extends:" + target;
        break;
      }
      case 13: {  // a snippet that probes one rule
        static const std::vector<std::string> snippets = {
            "[sweep]\n\"env.platform_radius\" = [0.5, 0.5]\n",
            "[sweep]\n\"env.platform_polar\" = [[0.5, 3.0], [0.5, 99.0]]\n",
            "[sweep]\n\"env.radius\" = [10.0, 2.0]\n",
            "[sweep]\n\"agent.plugin\" = [\"random\", \"oracle\", \"dtqn\"]\n",
            "[sweep]\n\"encoder.0.plugin\" = [\"sightlines_raw\"]\n",
            "[sweep]\n\"experiment.episodes\" = [1, 2]\n",
            "[[phase]]\nname = \"p\"\nepisodes = 1\n",
            "[[phase]]\nname = \"q\"\nepisodes = 2\nenv.num_sight_lines = 3\n",
            "[[encoder]]\nplugin = \"previous_action\"\n",
            "[env]\nplatform_polar = [0.5, 99]\n",
            "experiment.episodes = -1\n",
            "experiment.seeds = [0, 0]\n",
            "[[variant]]\nname = \"v\"\nexperiment.name = \"w\"\n",
            "[arena]\nx = 1\n",
            "x = 1979-05-27T07:32:00Z\n",
            "\"\\u0000\" = 1\n",
            "s = \"\"\"\n[[[[[[\n\"\"\"\n",
            "s = '''a''''\n",
            "\xef\xbb\xbf",
            "\0",
        };
        what = "snippet@" + Insert(in, snippets[Below(snippets.size())]);
        break;
      }
      default: {  // truncation
        const size_t at = Below(t.size() + 1);
        t.resize(at);
        what = "truncate@" + std::to_string(at);
        break;
      }
    }
    in.steps.push_back(what);
  }

  std::string RandomSet() {
    switch (Below(8)) {
      case 0:
        return "experiment.seeds=" + HugeArray();
      case 1:
        return "env.radius=" + Number();
      case 2: {
        std::string key = "a";
        for (size_t k = Size(30000); k > 1; --k) key += ".a";
        return key + "=1";
      }
      case 3:
        return "x=" + std::string(Size(3000), '[');
      case 4:
        return "env={" + Repeat("a.", Size(30000)) + "b=1}";
      case 5:
        return "agent.plugin=" + std::string(Below(2) ? "oracle" : "dtqn");
      case 6:
        return "sweep.\"env.platform_radius\"=[0.5,0.6]";
      default:
        return "experiment.episodes=" + Number();
    }
  }

  Rng& rng_;
  const std::vector<std::string>& corpus_;
  const std::vector<std::string>& names_;
};

TEST(ConfigFuzzTest, MutatedExperimentFilesLoadOrFailCleanly) {
  const uint64_t seed = EnvNumber("NAVLAB_FUZZ_SEED", 1);
  const uint64_t first = EnvNumber("NAVLAB_FUZZ_FIRST", 0);
  const uint64_t iterations = EnvNumber("NAVLAB_FUZZ_ITERATIONS", kIterations);
  const bool keep = EnvNumber("NAVLAB_FUZZ_KEEP", 0) != 0;
  const bool verbose = EnvNumber("NAVLAB_FUZZ_VERBOSE", 0) != 0;

  // The corpus, copied so that mutated files extend the original bases.
  const fs::path source = fs::path(NAVLAB_SOURCE_DIR) / "experiments";
  const fs::path work = fs::temp_directory_path() /
                        ("navlab_config_fuzz_" + std::to_string(getpid()));
  fs::remove_all(work);
  fs::create_directories(work / "experiments");
  fs::copy(source, work / "experiments", fs::copy_options::recursive);
  std::vector<fs::path> paths;
  for (const auto& entry :
       fs::recursive_directory_iterator(work / "experiments")) {
    if (entry.path().extension() == ".toml") paths.push_back(entry.path());
  }
  std::sort(paths.begin(), paths.end());
  ASSERT_GE(paths.size(), 10u);
  std::vector<std::string> corpus, names;
  for (const fs::path& p : paths) {
    corpus.push_back(ReadFile(p));
    names.push_back(p.filename().string());
  }
  std::cerr << "config fuzz: seed " << seed << ", inputs " << first << ".."
            << first + iterations << ", working folder " << work << "\n";

  const Registry registry = Registry::LoadDefault();
  ASSERT_NE(registry.Find("dtqn"), nullptr) << "the plugins are not built";
  const fs::path out = work / "out";

  int refused = 0, accepted = 0, built = 0;
  bool failed = false;
  double slowest = 0.0;
  uint64_t slowest_input = 0;
  for (uint64_t k = first; k < first + iterations; ++k) {
    Rng rng(DeriveSeed(seed, "fuzz", k));
    Input in;
    in.file = rng.UniformInt(paths.size());
    in.text = corpus[in.file];
    Mutator(rng, corpus, names).Mutate(in);
    const fs::path& path = paths[in.file];
    WriteFile(path, in.text);
    if (keep) {
      std::string sets;
      for (const auto& s : in.sets) sets += s + "\n";
      WriteFile(work / ("input_" + std::to_string(k) + ".toml"), in.text);
      WriteFile(work / ("input_" + std::to_string(k) + ".sets"), sets);
    }

    std::string failure, outcome = "ok";
    const auto start = std::chrono::steady_clock::now();
    size_t groups = 0;
    try {
      const Experiment e = LoadExperiment(path, in.sets, /*expand=*/false);
      groups = e.groups.size();
      if (k % kBuildEvery == 0 && groups <= kBuildGroups) {
        ValidateTrials(registry, e);
        ++built;
      } else {
        for (const TrialGroup& g : e.groups) ResolveTrial(registry, g.first);
      }
      CheckOutputFolder(e, out, true);
      ++accepted;
    } catch (const ConfigError& e) {
      ++refused;
      outcome = e.message();
      if (e.message().empty()) failure = "a ConfigError without a message";
    } catch (const UsageError& e) {
      ++refused;
      outcome = e.what();
    } catch (const std::exception& e) {
      failure = std::string(
                    "an exception other than ConfigError and "
                    "UsageError: ") +
                e.what();
    } catch (...) {
      failure = "an exception of unknown type";
    }
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
            .count();
    if (seconds > slowest) {
      slowest = seconds;
      slowest_input = k;
    }
    if (failure.empty() &&
        seconds > kSecondsPerInput + kSecondsPerGroup *
                                         static_cast<double>(groups)) {
      failure = "took " + std::to_string(seconds) + " s";
    }
    if (verbose) {
      std::cerr << k << " " << names[in.file] << " " << seconds
                << " s: " << outcome.substr(0, 120) << "\n";
    }
    if (!failure.empty()) {
      const fs::path kept = work / ("failed_" + std::to_string(k) + ".toml");
      WriteFile(kept, in.text);
      std::string steps, sets;
      for (const auto& s : in.steps) steps += " " + s;
      for (const auto& s : in.sets) sets += " --set '" + s.substr(0, 200) + "'";
      ADD_FAILURE() << "input " << k << " (seed " << seed << ", "
                    << names[in.file] << ":" << steps << ";" << sets
                    << "): " << failure << "\n  kept as " << kept;
      failed = true;
    }
    WriteFile(path, corpus[in.file]);  // restore
  }
  std::cerr << "config fuzz: " << accepted << " accepted, " << refused
            << " refused (" << built << " with objects built); slowest input "
            << slowest_input << ": " << slowest << " s\n";
  // the mutations are meant to reach the checks, not only the TOML parser
  EXPECT_GT(accepted, 0);
  if (!keep && !failed) fs::remove_all(work);
}

}  // namespace
}  // namespace navlab
