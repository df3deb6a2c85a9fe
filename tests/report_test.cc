// The end of `navlab run` and `navlab report`: what a run prints when its
// output is not a terminal (plain lines, no carriage return), the report a
// complete run makes (and that --overwrite replaces), a report that fails
// (a warning, the run's exit code unchanged), and the command line that
// `navlab report` hands the Python package (tested through NAVLAB_PYTHON
// stand-ins that record it).
//
// Every test binary runs with NAVLAB_NO_REPORT=1 (tests/testing/
// no_report.cc); the tests of the report unset it.
#include <fcntl.h>
#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "config.h"
#include "registry.h"
#include "runner.h"
#include "testing/cli_testing.h"

extern char** environ;

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;
using ::testing::StartsWith;

const fs::path kNavlab = fs::path(NAVLAB_BINARY_DIR) / "bin" / "navlab";

std::vector<std::string> Lines(const std::string& text) {
  std::vector<std::string> lines;
  std::istringstream in(text);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  return lines;
}

// Sets (or, with nullopt, unsets) an environment variable for a scope.
class ScopedEnv {
 public:
  ScopedEnv(const char* name, std::optional<std::string> value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old;
    if (value) {
      setenv(name, value->c_str(), 1);
    } else {
      unsetenv(name);
    }
  }
  ~ScopedEnv() {
    if (old_) {
      setenv(name_, old_->c_str(), 1);
    } else {
      unsetenv(name_);
    }
  }

 private:
  const char* name_;
  std::optional<std::string> old_;
};

// What the report's interpreter needs (the host checks before it runs it).
bool PythonHasTheReportPackages() {
  static const bool ok =
      std::system(
          "/usr/bin/python3 -c 'import matplotlib, numpy, scipy, pandas' "
          ">/dev/null 2>&1") == 0;
  return ok;
}

#define SKIP_WITHOUT_PYTHON()                                               \
  if (!PythonHasTheReportPackages())                                        \
  GTEST_SKIP()                                                              \
      << "/usr/bin/python3 cannot import matplotlib, numpy, scipy, pandas " \
         "(apt-get install python3-matplotlib python3-pandas python3-scipy)"

// Runs the navlab binary with stdout and stderr into one pipe (not a
// terminal) and returns its exit code and everything it printed.
Result Spawn(const std::vector<std::string>& args) {
  std::vector<std::string> all = {kNavlab.string()};
  all.insert(all.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& a : all) argv.push_back(a.data());
  argv.push_back(nullptr);
  int fds[2];
  if (pipe(fds) != 0) return {-1, "", "pipe failed"};
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, fds[1], STDERR_FILENO);
  posix_spawn_file_actions_addclose(&actions, fds[0]);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, kNavlab.c_str(), &actions, nullptr,
                             argv.data(), environ);
  posix_spawn_file_actions_destroy(&actions);
  close(fds[1]);
  std::string output;
  char buffer[4096];
  for (ssize_t n; rc == 0 && (n = read(fds[0], buffer, sizeof buffer)) != 0;) {
    if (n < 0 && errno == EINTR) continue;
    if (n < 0) break;
    output.append(buffer, static_cast<size_t>(n));
  }
  close(fds[0]);
  if (rc != 0) return {-1, "", "spawn failed"};
  int status = 0;
  waitpid(pid, &status, 0);
  return {WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status),
          output, ""};
}

class ReportTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("navlab_report_" +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }

  fs::path Write(const std::string& name, const std::string& text) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p) << text;
    return p;
  }

  // Two seeds of a random agent: an acquisition and a probe.
  fs::path Small(int episodes = 3) {
    return Write("small.toml", fmt::format(R"([experiment]
name = "small"
seeds = [0, 1]

[env]
plugin = "circular_mwm"

[agent]
plugin = "random"

[[phase]]
name = "acquisition"
episodes = {}

[[phase]]
name = "probe"
episodes = 2
learn = false
env.platform_present = false
)",
                                           episodes));
  }

  // An executable stand-in for the Python interpreter: `body`, a bash
  // script; "$@" are the host's arguments.
  fs::path FakePython(const std::string& body) {
    const fs::path p = Write("bin/python3", "#!/bin/bash\n" + body);
    fs::permissions(p, fs::perms::owner_all);
    return p;
  }

  // Files in `dir` that navlab names as temporary (a report being made).
  static std::vector<std::string> Temporaries(const fs::path& dir) {
    std::vector<std::string> out;
    for (const auto& e : fs::directory_iterator(dir)) {
      const std::string name = e.path().filename().string();
      if (name.size() > 4 && name.rfind(".tmp") == name.size() - 4)
        out.push_back(name);
    }
    return out;
  }

  fs::path dir_;
};

// Through a pipe: no carriage return or escape sequence; one line per trial
// that ends; then the completion line, the summary and where the report is
// (here: not made, as NAVLAB_NO_REPORT is set).
TEST_F(ReportTest, ARunThroughAPipePrintsPlainLines) {
  const fs::path out = dir_ / "run";
  const Result r =
      Spawn({"run", Small().string(), "--out", out.string(), "--jobs", "1"});
  ASSERT_EQ(r.code, 0) << r.out;
  EXPECT_EQ(r.out.find('\r'), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find('\033'), std::string::npos) << r.out;
  const std::vector<std::string> lines = Lines(r.out);
  ASSERT_GE(lines.size(), 4u) << r.out;
  for (int seed = 0; seed < 2; ++seed) {
    const std::string prefix =
        fmt::format("trial seed_{}: complete, 5 episodes in ", seed);
    const auto n =
        std::count_if(lines.begin(), lines.end(), [&](const std::string& l) {
          return l.rfind(prefix, 0) == 0 && l.size() > 2 &&
                 l.substr(l.size() - 2) == " s";
        });
    EXPECT_EQ(n, 1) << r.out;
  }
  EXPECT_EQ(lines[2], "2 of 2 trial(s) completed; results in " + out.string())
      << r.out;
  EXPECT_EQ(lines[3], "summary: 2 of 2 trial(s) complete") << r.out;
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("last 100 episodes of phase \"acquisition\""),
                    HasSubstr("episodes of phase \"probe\"")));
  EXPECT_EQ(lines.back(),
            "report: not made (NAVLAB_NO_REPORT is set); make it with: "
            "navlab report " +
                out.string());
  EXPECT_FALSE(fs::exists(out / "report"));
}

// In a log, the progress comes as lines with an ETA (every
// log_every_seconds; a minute by default), never redrawn.
TEST_F(ReportTest, ALogGetsProgressLinesWithAnEta) {
  Registry registry = Registry::FindDefault({});
  const Experiment experiment = LoadExperiment(Small(1500));
  registry.LoadFor(experiment);
  RunOptions options;
  options.output = dir_ / "run";
  options.jobs = 1;
  options.progress = ProgressOutput::kLog;
  options.log_every_seconds = 0.02;
  ::testing::internal::CaptureStderr();
  const RunReport report = RunExperiment(registry, experiment, options);
  const std::string log = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(report.completed, 2);
  EXPECT_EQ(log.find('\r'), std::string::npos) << log;
  EXPECT_EQ(log.find('\033'), std::string::npos) << log;
  int progress = 0;
  for (const std::string& l : Lines(log)) {
    if (l.rfind("progress: [", 0) != 0) continue;
    ++progress;
    EXPECT_THAT(l, AllOf(HasSubstr(" trials] "), HasSubstr("/3004 episodes"),
                         HasSubstr("ETA ")));
  }
  EXPECT_GE(progress, 1) << "the run took less than 0.02 s?\n" << log;
}

TEST_F(ReportTest, ACompleteRunMakesTheReportAndOverwriteReplacesIt) {
  SKIP_WITHOUT_PYTHON();
  const ScopedEnv report_on("NAVLAB_NO_REPORT", std::nullopt);
  const fs::path out = dir_ / "run";
  const std::string file = Small().string();
  Result r = Cli({"run", file, "--out", out.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out).back(),
            "report: " + (out / "report" / "index.html").string())
      << r.out;
  EXPECT_THAT(ReadFile(out / "report" / "index.html"), HasSubstr("<title>"));
  EXPECT_THAT(ReadFile(out / "report" / "navlab_report.toml"),
              AllOf(HasSubstr("\"index.html\""), HasSubstr(out.string())));
  EXPECT_TRUE(Temporaries(out).empty());

  // --overwrite deletes the report with the rest (it is navlab's), and the
  // new run makes a new one
  std::filesystem::remove(out / "report" / "index.html");
  r = Cli({"run", file, "--out", out.string(), "--overwrite"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(fs::exists(out / "report" / "index.html"));

  // a file navlab did not write, in the report's folder: --overwrite and
  // navlab report refuse, and leave it
  Write("run/report/notes.txt", "mine");
  r = Cli({"run", file, "--out", out.string(), "--overwrite"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("report/notes.txt"));
  r = Cli({"report", out.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("refuses"), HasSubstr("notes.txt")));
  EXPECT_EQ(ReadFile(out / "report" / "notes.txt"), "mine");
  EXPECT_TRUE(fs::exists(out / "report" / "index.html"));

  // a folder navlab report did not make is not replaced either
  Write("other/keep.txt", "mine");
  r = Cli({"report", out.string(), "--out", (dir_ / "other").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("not made by navlab report"));
  EXPECT_EQ(ReadFile(dir_ / "other" / "keep.txt"), "mine");
}

TEST_F(ReportTest, NoReportAndIncompleteRunsSayHowToMakeIt) {
  const ScopedEnv report_on("NAVLAB_NO_REPORT", std::nullopt);
  const fs::path out = dir_ / "run";
  Result r =
      Cli({"run", Small().string(), "--out", out.string(), "--no-report"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(Lines(r.out).back(),
            "report: not made (--no-report); make it with: navlab report " +
                out.string());
  EXPECT_FALSE(fs::exists(out / "report"));
  // a shard makes none: the other shards' trials are missing
  const fs::path sharded = dir_ / "sharded";
  r = Cli(
      {"run", Small().string(), "--out", sharded.string(), "--shard", "1/2"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(
      r.out,
      HasSubstr(
          "summary: 1 of 2 trial(s) complete, 1 missing (1 not started)"));
  EXPECT_EQ(Lines(r.out).back(),
            "report: not made by a shard; once every shard has ended: "
            "navlab report " +
                sharded.string());
  EXPECT_FALSE(fs::exists(sharded / "report"));
}

// A report that cannot be made (here: no interpreter) is a warning with the
// hint and the command to retry; the run's exit code stays 0.
TEST_F(ReportTest, AFailingReportWarnsAndLeavesTheExitCode) {
  const ScopedEnv report_on("NAVLAB_NO_REPORT", std::nullopt);
  const ScopedEnv python("NAVLAB_PYTHON", (dir_ / "no" / "python3").string());
  const fs::path out = dir_ / "run";
  const Result r = Cli({"run", Small().string(), "--out", out.string()});
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(
      r.err,
      AllOf(HasSubstr("warning: the report was not made"),
            HasSubstr("apt-get install python3-matplotlib python3-pandas "
                      "python3-scipy"),
            HasSubstr("retry: navlab report " + out.string())));
  EXPECT_EQ(Lines(r.out).back(),
            "report: not made (see the warning); retry: navlab report " +
                out.string());
  EXPECT_FALSE(fs::exists(out / "report"));
  EXPECT_TRUE(Temporaries(out).empty());
}

TEST_F(ReportTest, AMissingInterpreterOrPackageIsExitCodeTwoWithTheHint) {
  const fs::path out = dir_ / "run";
  ASSERT_EQ(Cli({"run", Small().string(), "--out", out.string()}).code, 0);
  {
    const ScopedEnv python("NAVLAB_PYTHON", (dir_ / "no" / "python3").string());
    const Result r = Cli({"report", out.string()});
    EXPECT_EQ(r.code, 2);
    EXPECT_THAT(r.err, AllOf(HasSubstr("cannot run"), HasSubstr("No such file"),
                             HasSubstr("scripts/dev.sh run"),
                             HasSubstr("apt-get install python3-matplotlib")));
  }
  if (!fs::exists("/usr/bin/python3")) GTEST_SKIP() << "no /usr/bin/python3";
  // Debian's Python without its site packages: no matplotlib, numpy, ...
  const ScopedEnv python(
      "NAVLAB_PYTHON",
      FakePython("exec /usr/bin/python3 -S \"$@\"\n").string());
  const Result r = Cli({"report", out.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(
      r.err,
      AllOf(HasSubstr("cannot import: matplotlib, numpy, scipy, pandas"),
            HasSubstr("apt-get install python3-matplotlib python3-pandas "
                      "python3-scipy")));
  EXPECT_FALSE(fs::exists(out / "report"));
  EXPECT_TRUE(Temporaries(out).empty());
}

// The command line of the package: python -m navlab_report RUN_DIR --out
// <a new folder beside DIR> --navlab <navlab> --quiet [the other
// arguments], with the package's folder first on PYTHONPATH; its exit code
// is navlab report's, and a failed report leaves nothing behind.
TEST_F(ReportTest, TheReportGetsItsCommandLineAndItsExitCodeIsTheReports) {
  SKIP_WITHOUT_PYTHON();
  const fs::path out = dir_ / "run";
  ASSERT_EQ(Cli({"run", Small().string(), "--out", out.string()}).code, 0);
  const fs::path calls = dir_ / "calls";
  const ScopedEnv pythonpath("PYTHONPATH", "/elsewhere");
  const ScopedEnv python(
      "NAVLAB_PYTHON",
      FakePython(fmt::format("if [ \"$1\" = -m ]; then\n"
                             "  printf '%s\\n' \"$PYTHONPATH\" \"$@\" > '{}'\n"
                             "  for a; do [ \"$a\" = --exit ] && exit 5; done\n"
                             "fi\n"
                             "exec /usr/bin/python3 \"$@\"\n",
                             calls.string()))
          .string());
  const fs::path report = dir_ / "elsewhere" / "report";
  // (DIR/ names DIR)
  Result r = Cli({"report", out.string(), "--out", report.string() + "/"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(r.out, "report: " + (report / "index.html").string() + "\n");
  const std::vector<std::string> args = Lines(ReadFile(calls));
  ASSERT_EQ(args.size(), 9u) << ReadFile(calls);
  const fs::path package =
      fs::path(NAVLAB_BINARY_DIR) / "share" / "navlab" / "python";
  EXPECT_EQ(args[0], package.string() + ":/elsewhere");
  EXPECT_EQ(args[1], "-m");
  EXPECT_EQ(args[2], "navlab_report");
  EXPECT_EQ(args[3], out.string());
  EXPECT_EQ(args[4], "--out");
  // written beside the folder, then renamed
  EXPECT_EQ(fs::path(args[5]).parent_path(), report.parent_path());
  EXPECT_THAT(fs::path(args[5]).filename().string(), StartsWith(".report."));
  EXPECT_EQ(args[6], "--navlab");
  EXPECT_EQ(fs::weakly_canonical(args[7]), fs::weakly_canonical(kNavlab));
  EXPECT_EQ(args[8], "--quiet");  // navlab says where the report is
  EXPECT_TRUE(fs::exists(report / "index.html"));

  // the other arguments go on to the package; its exit code is the command's
  r = Cli({"report", out.string(), "--exit", "now"});
  EXPECT_EQ(r.code, 5);
  EXPECT_EQ(Lines(ReadFile(calls)).back(), "now");
  EXPECT_FALSE(fs::exists(out / "report"));
  EXPECT_TRUE(Temporaries(out).empty());
}

TEST_F(ReportTest, ReportRefusesWhatIsNotARunFolder) {
  Result r = Cli({"report", dir_.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("not a navlab run folder (no trials.csv)"));
  r = Cli({"report"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("report needs a run folder"));
  r = Cli({"report", "--flag", dir_.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("takes the run folder first"));
  Write("run/trials.csv", "trial,variant,seed,env,agent,path\n");
  Write("file", "x");
  r = Cli(
      {"report", (dir_ / "run").string(), "--out", (dir_ / "file").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("is not a folder"));
}

TEST_F(ReportTest, HelpShowsTheCommandAndThePackagesOptions) {
  const Result r = Cli({"report", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out, HasSubstr("usage: navlab report RUN_DIR [--out DIR]"));
  if (fs::exists("/usr/bin/python3")) {
    EXPECT_THAT(r.out, AllOf(HasSubstr("The report package's options"),
                             HasSubstr("--navlab")));
  }
}

}  // namespace
}  // namespace navlab
