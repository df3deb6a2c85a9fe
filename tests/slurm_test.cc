// `navlab slurm`: the job-array script it writes (checked against a golden
// file and run under bash with stand-ins for navlab, sbatch and scontrol),
// the files it refuses to replace and the options it refuses. The real
// cluster test is tests/slurm/run_slurm_test.sh.
#include "slurm.h"

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <vector>

#include "cli.h"
#include "testing/cli_testing.h"

namespace navlab {
namespace {

namespace fs = std::filesystem;
using Result = test_support::CliResult;
using test_support::Cli;
using test_support::ReadFile;
using ::testing::AllOf;
using ::testing::HasSubstr;
using ::testing::Not;

// A word for `sh -c`.
std::string Quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// Runs `command` with sh; returns its exit code.
int Shell(const std::string& command) {
  const int status = std::system(command.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

class SlurmTest : public ::testing::Test {
 protected:
  void SetUp() override {
    // a space in every path: the script must quote them
    dir_ =
        fs::temp_directory_path() /
        ("navlab slurm " +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path Write(const fs::path& name, const std::string& text) {
    const fs::path p = dir_ / name;
    fs::create_directories(p.parent_path());
    std::ofstream(p) << text;
    return p;
  }

  // An executable stand-in: a bash script.
  fs::path Stub(const std::string& name, const std::string& body) {
    const fs::path p = Write(fs::path("bin") / name, "#!/bin/bash\n" + body);
    fs::permissions(p, fs::perms::owner_all, fs::perm_options::add);
    return p;
  }

  // 3 trials (seeds 0-2) of 2 episodes, random agent.
  fs::path Experiment() {
    return Write("exps/small.toml", R"([experiment]
name = "small"
seeds = [0, 1, 2]
episodes = 2

[env]
plugin = "circular_mwm"

[agent]
plugin = "random"
)");
  }

  // A job of 5 trials in 3 shards whose tasks run `navlab` (a stand-in).
  SlurmJob Job(const fs::path& navlab) {
    SlurmJob job;
    job.name = "small";
    job.trials = 5;
    job.file = dir_ / "exps" / "small.toml";
    job.output = dir_ / "my runs" / "small";
    job.options.sets = {"env.platform_radius=1.0",
                        "experiment.description=it's"};
    job.options.navlab = navlab;
    job.options.shards = 3;
    job.options.cpus = 2;
    job.options.script = dir_ / "my runs" / "small.slurm.sh";
    return job;
  }

  fs::path dir_;
};

TEST_F(SlurmTest, ScriptMatchesTheGoldenFile) {
  // Regenerate with NAVLAB_UPDATE_GOLDEN=1 after a deliberate change.
  const fs::path golden =
      fs::path(NAVLAB_TEST_DATA_DIR) / "golden" / "slurm_script.sh";
  SlurmJob job;
  job.name = "small";
  job.trials = 4;
  job.file = "/data/my exps/small.toml";
  job.output = "/data/my runs/small";
  job.options.sets = {"env.platform_radius=1.0",
                      "experiment.description=it's \"quoted\""};
  job.options.navlab = "/opt/navlab/bin/navlab";
  job.options.plugin_dirs = {"/opt/my plugins"};
  job.options.script = "/data/my runs/small.slurm.sh";
  job.options.partition = "long";
  job.options.time = "12:00:00";
  job.options.mem = "4G";
  job.options.account = "lab";
  job.options.cpus = 2;
  job.options.shards = 4;
  job.options.array_max = 2;
  const std::string text = SlurmScript(job);
  if (std::getenv("NAVLAB_UPDATE_GOLDEN")) {
    std::ofstream(golden) << text;
  }
  EXPECT_EQ(text, ReadFile(golden))
      << "rerun with NAVLAB_UPDATE_GOLDEN=1 if intended";
}

TEST_F(SlurmTest, WritesTheScriptForAnExperiment) {
  const fs::path out = dir_ / "my runs" / "small";
  const Result r =
      Cli({"slurm", Experiment().string(), "--out", out.string(), "--set",
           "experiment.seeds=[0, 1, 2, 3]", "--set", "env.platform_radius=1.0",
           "--cpus", "2", "--array-max", "3", "--time", "1-00:00:00"});
  ASSERT_EQ(r.code, 0) << r.err;
  const fs::path script = dir_ / "my runs" / "small.slurm.sh";
  EXPECT_THAT(r.out, HasSubstr("wrote " + script.string()));
  const std::string text = ReadFile(script);
  EXPECT_THAT(text,
              AllOf(HasSubstr("\n" + std::string(kSlurmScriptMarker) + "\n"),
                    HasSubstr("\n#SBATCH --array=1-4%3\n"),
                    HasSubstr("\n#SBATCH --cpus-per-task=2\n"),
                    HasSubstr("\n#SBATCH --time=1-00:00:00\n"),
                    HasSubstr("\n#SBATCH --requeue\n"),
                    HasSubstr("\n#SBATCH --signal=B:USR1@120\n"),
                    Not(HasSubstr("--partition=")), Not(HasSubstr("--mem="))));
  // the log file pattern is quoted for sbatch, the paths for bash
  EXPECT_THAT(text, HasSubstr("\n#SBATCH --output=\"" + out.string() +
                              "/.navlab/slurm/%A_%a.log\"\n"));
  EXPECT_THAT(text, HasSubstr("\nout='" + out.string() + "'\n"));
  EXPECT_THAT(text, HasSubstr("\nfile='" +
                              (dir_ / "exps" / "small.toml").string() + "'\n"));
  EXPECT_THAT(text, HasSubstr("\nsets=(--set 'experiment.seeds=[0, 1, 2, 3]' "
                              "--set env.platform_radius=1.0)\n"));
  EXPECT_THAT(text,
              AllOf(HasSubstr("\ntrials=4\n"), HasSubstr("\nshards=4\n")));
  // the tasks run this very binary
  EXPECT_THAT(text,
              HasSubstr("\nnavlab=" +
                        fs::read_symlink("/proc/self/exe").string() + "\n"));
  EXPECT_TRUE(fs::is_directory(out / ".navlab" / "slurm"));
  EXPECT_NE(fs::status(script).permissions() & fs::perms::owner_exec,
            fs::perms::none);
  EXPECT_EQ(Shell("bash -n " + Quote(script.string())), 0);

  // Written again, it is replaced; --shards makes fewer, larger tasks.
  // (into another folder: this one holds the run of the first --set options)
  const Result again =
      Cli({"slurm", Experiment().string(), "--out", (dir_ / "other").string(),
           "--shards", "2", "--script", script.string()});
  ASSERT_EQ(again.code, 0) << again.err;
  EXPECT_THAT(
      ReadFile(script),
      AllOf(HasSubstr("\n#SBATCH --array=1-2\n"), HasSubstr("\ntrials=3\n"),
            HasSubstr("\nshards=2\n"), HasSubstr("\nsets=()\n")));
}

TEST_F(SlurmTest, DefaultsToTheRunFolderOfNavlabRun) {
  const fs::path cwd = fs::current_path();
  const fs::path file = Experiment();
  fs::current_path(dir_);
  const Result r = Cli({"slurm", "exps/small.toml", "--script", "jobs/a.sh"});
  fs::current_path(cwd);
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string text = ReadFile(dir_ / "jobs" / "a.sh");
  EXPECT_THAT(text, AllOf(HasSubstr("\nout='" +
                                    (dir_ / "runs" / "small").string() + "'\n"),
                          HasSubstr("\nfile='" + file.string() + "'\n")));
}

TEST_F(SlurmTest, RefusesToReplaceAFileItDidNotWrite) {
  const fs::path notes = Write("my runs/small.slurm.sh", "echo my own job\n");
  const fs::path out = dir_ / "my runs" / "small";
  Result r = Cli({"slurm", Experiment().string(), "--out", out.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr(notes.string()),
                           HasSubstr("was not written by `navlab slurm`"),
                           HasSubstr("hint: --script PATH")));
  EXPECT_EQ(ReadFile(notes), "echo my own job\n");

  // nor the experiment file, nor a folder
  r = Cli({"slurm", Experiment().string(), "--script", Experiment().string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(ReadFile(Experiment()), HasSubstr("name = \"small\""));
  fs::create_directories(dir_ / "folder");
  r = Cli(
      {"slurm", Experiment().string(), "--script", (dir_ / "folder").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("is not a file"));
}

TEST_F(SlurmTest, MarksTheRunFolderSoThatStatusListsTheTrials) {
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"slurm", Experiment().string(), "--out", out.string()}).code,
            0);
  // before any task has started, as the first task would leave it
  const Result status = Cli({"status", out.string()});
  EXPECT_EQ(status.code, 3) << status.err;
  EXPECT_THAT(status.out, HasSubstr("3 not started"));
  // a task's `navlab run --shard K/N --resume` takes the folder
  const Result run = Cli({"run", Experiment().string(), "--out", out.string(),
                          "--shard", "2/3", "--resume"});
  EXPECT_EQ(run.code, 0) << run.err;
  // written again, the script is fine with the folder
  EXPECT_EQ(Cli({"slurm", Experiment().string(), "--out", out.string()}).code,
            0);
}

TEST_F(SlurmTest, RefusesARunFolderItCannotUse) {
  // another experiment's run: refused now, not by each task in the queue
  const fs::path out = dir_ / "out";
  ASSERT_EQ(Cli({"slurm", Experiment().string(), "--out", out.string()}).code,
            0);
  Result r = Cli({"slurm", Experiment().string(), "--out", out.string(),
                  "--set", "experiment.episodes=3"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("holds a run of another experiment"),
                           HasSubstr("hint: choose another folder")));
  // a folder of the user's
  const fs::path notes = dir_ / "notes";
  Write("notes/thesis.txt", "precious");
  r = Cli({"slurm", Experiment().string(), "--out", notes.string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("is not a navlab run folder"));
  EXPECT_FALSE(fs::exists(notes / ".navlab"));
  EXPECT_FALSE(fs::exists(dir_ / "notes.slurm.sh"));
  // a file
  Write("file", "data");
  r = Cli({"slurm", Experiment().string(), "--out", (dir_ / "file").string()});
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(ReadFile(dir_ / "file"), "data");
}

TEST_F(SlurmTest, BadOptionsExitTwoWithAHint) {
  const std::string file = Experiment().string();
  const std::vector<std::vector<std::string>> bad = {
      {"--time", "soon"},     {"--time", "2"},       {"--time", "1:2:3:4"},
      {"--mem", "12X"},       {"--mem", "0"},        {"--cpus", "0"},
      {"--shards", "0"},      {"--shards", "4"},     {"--array-max", "0"},
      {"--partition", "a b"}, {"--account", "x;rm"}, {"--nodes", "2"},
  };
  for (const auto& options : bad) {
    std::vector<std::string> args = {"slurm", file, "--out",
                                     (dir_ / "out").string()};
    args.insert(args.end(), options.begin(), options.end());
    const Result r = Cli(args);
    EXPECT_EQ(r.code, 2) << options[0] << " " << options[1];
    EXPECT_THAT(r.err, HasSubstr("hint:")) << options[0] << " " << options[1];
  }
  EXPECT_FALSE(fs::exists(dir_ / "out.slurm.sh"));
  const Result no_file = Cli({"slurm"});
  EXPECT_EQ(no_file.code, 2);
  EXPECT_THAT(no_file.err, HasSubstr("hint: navlab slurm"));
  // a bad experiment is refused as `navlab validate` refuses it
  const Result bad_value =
      Cli({"slurm", file, "--set", "env.platform_radius=-1"});
  EXPECT_EQ(bad_value.code, 2);
  EXPECT_THAT(bad_value.err, HasSubstr("platform_radius"));
  // an output path an #SBATCH line cannot carry
  const Result backslash =
      Cli({"slurm", file, "--out", (dir_ / "a\\b").string()});
  EXPECT_EQ(backslash.code, 2);
  EXPECT_THAT(backslash.err, HasSubstr("backslash"));
}

TEST_F(SlurmTest, SubmitRunsSbatchForTheArrayThenTheCheckJob) {
  // sbatch: records its arguments, answers job ids 101, 102
  const fs::path calls = dir_ / "sbatch calls";
  const fs::path bin =
      Stub("sbatch", "n=0; [ -e " + Quote(calls.string()) +
                         " ] && n=$(wc -l < " + Quote(calls.string()) +
                         ")\n"
                         "echo \"$*\" >> " +
                         Quote(calls.string()) +
                         "\n"
                         "echo \"$((101 + n));cluster\"\n")
          .parent_path();
  const std::string path = std::getenv("PATH");
  setenv("PATH", (bin.string() + ":" + path).c_str(), 1);
  const fs::path out = dir_ / "my runs" / "small";
  const Result r =
      Cli({"slurm", Experiment().string(), "--out", out.string(), "--submit"});
  setenv("PATH", path.c_str(), 1);
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("submitted the job array 101 (3 task(s))"),
                           HasSubstr("submitted the check job 102")));
  const fs::path script = dir_ / "my runs" / "small.slurm.sh";
  EXPECT_EQ(ReadFile(calls),
            "--parsable " + script.string() + "\n" +
                "--parsable --array=0 --dependency=afterany:101 "
                "--job-name=navlab-small-check --cpus-per-task=1 --time=30 "
                "--no-requeue --output=" +
                out.string() + "/.navlab/slurm/check_%A.log " +
                script.string() + " check\n");
}

TEST_F(SlurmTest, SubmitWithoutSbatchFails) {
  const std::string path = std::getenv("PATH");
  setenv("PATH", (dir_ / "nothing here").c_str(), 1);
  const Result r = Cli({"slurm", Experiment().string(), "--out",
                        (dir_ / "out").string(), "--submit"});
  setenv("PATH", path.c_str(), 1);
  EXPECT_EQ(r.code, 1);
  EXPECT_THAT(r.err, HasSubstr("bash " + (dir_ / "out.slurm.sh").string()));
}

// How the test stops a running task: not at all, as SLURM does before the
// time limit (USR1 to the task's shell only), or as on scancel, preemption
// and scontrol requeue (TERM to every process of the task).
enum class Stop { kNone, kWarning, kTermAll };

// Runs the script as array task `task` of job 7 with 2 cores, navlab and
// scontrol replaced by stand-ins that record their arguments; the navlab
// stand-in runs `navlab_body`. Returns the shell's exit code.
class SlurmTaskTest : public SlurmTest {
 protected:
  int RunTask(int task, const std::string& navlab_body,
              Stop stop = Stop::kNone) {
    const fs::path navlab =
        Stub("navlab", "printf '%s\\n' \"$@\" > " + Quote(args_.string()) +
                           "\n" + navlab_body);
    Stub("scontrol", "echo \"$*\" >> " + Quote(scontrol_.string()) + "\n");
    SlurmJob job = Job(navlab);
    const fs::path script = job.options.script;
    fs::create_directories(script.parent_path());
    std::ofstream(script) << SlurmScript(job);
    const std::string env = fmt::format(
        "PATH={}:\"$PATH\" SLURM_ARRAY_JOB_ID=7 SLURM_ARRAY_TASK_ID={} "
        "SLURM_CPUS_PER_TASK=2 SLURM_JOB_ID=9",
        Quote((dir_ / "bin").string()), task);
    std::string command = env + " bash " + Quote(script.string());
    if (stop != Stop::kNone) {
      // the task in a process group of its own; once navlab runs, signal
      // the shell or the whole group
      command =
          "set -m; " + command + " & p=$!; for i in $(seq 100); do [ -e " +
          Quote(args_.string()) + " ] && break; sleep 0.05; done; sleep 0.2; " +
          (stop == Stop::kWarning ? "kill -USR1 $p" : "kill -TERM -- -$p") +
          "; wait $p";
    }
    return Shell("bash -c " + Quote(command) + " > " +
                 Quote((dir_ / "log").string()) + " 2>&1");
  }

  std::vector<std::string> NavlabArgs() {
    std::vector<std::string> lines;
    std::istringstream in(ReadFile(args_));
    for (std::string line; std::getline(in, line);) lines.push_back(line);
    return lines;
  }

  fs::path args_;      // the navlab stand-in's arguments, one a line
  fs::path scontrol_;  // the scontrol stand-in's calls

  void SetUp() override {
    SlurmTest::SetUp();
    args_ = dir_ / "navlab args";
    scontrol_ = dir_ / "scontrol calls";
  }
};

TEST_F(SlurmTaskTest, RunsItsShardWithTheSetsAndTheCores) {
  ASSERT_EQ(RunTask(2, "exit 0\n"), 0) << ReadFile(dir_ / "log");
  // task 2 of 3 over 5 trials has trials 1 and 4: two jobs of one thread
  const std::vector<std::string> expected = {
      "run",
      (dir_ / "exps" / "small.toml").string(),
      "--out",
      (dir_ / "my runs" / "small").string(),
      "--shard",
      "2/3",
      "--resume",
      "--jobs",
      "2",
      "--threads",
      "1",
      "--set",
      "env.platform_radius=1.0",
      "--set",
      "experiment.description=it's"};
  EXPECT_EQ(NavlabArgs(), expected);
  EXPECT_FALSE(fs::exists(scontrol_));
  // task 3 has trial 2 only: one job, both cores for its agent
  ASSERT_EQ(RunTask(3, "exit 0\n"), 0);
  const std::vector<std::string> args = NavlabArgs();
  ASSERT_GT(args.size(), 10u);
  EXPECT_EQ(args[7] + " " + args[8] + " " + args[9] + " " + args[10],
            "--jobs 1 --threads 2");
}

// navlab: on TERM, "saves" (a line in bin/saved) after a moment and exits 75
constexpr const char* kSavesOnTerm =
    "trap 'sleep 0.3; echo saved >> \"$(dirname \"$0\")/saved\"; exit 75' "
    "TERM\n"
    "for i in $(seq 200); do sleep 0.05; done\nexit 0\n";

TEST_F(SlurmTaskTest, BeforeTheTimeLimitNavlabSavesAndTheTaskRequeuesItself) {
  EXPECT_EQ(RunTask(1, kSavesOnTerm, Stop::kWarning), 75) << ReadFile(dir_ / "log");
  EXPECT_EQ(ReadFile(dir_ / "bin" / "saved"), "saved\n") << "navlab got one TERM";
  EXPECT_EQ(ReadFile(scontrol_), "requeue 7_1\n");
  EXPECT_THAT(ReadFile(dir_ / "log"),
              AllOf(HasSubstr("saved its state and stopped (exit 75)"),
                    HasSubstr("requeueing 7_1")));
}

TEST_F(SlurmTaskTest, StoppedBySlurmNavlabSavesAndSlurmDecidesTheRequeue) {
  EXPECT_EQ(RunTask(1, kSavesOnTerm, Stop::kTermAll), 75) << ReadFile(dir_ / "log");
  // the shell waited for navlab, and did not pass it a second TERM
  EXPECT_EQ(ReadFile(dir_ / "bin" / "saved"), "saved\n");
  EXPECT_FALSE(fs::exists(scontrol_));
  EXPECT_THAT(ReadFile(dir_ / "log"), HasSubstr("SLURM stopped the task"));
}

TEST_F(SlurmTaskTest, AFailedRunIsNotRequeued) {
  EXPECT_EQ(RunTask(1, "exit 1\n"), 1);
  EXPECT_FALSE(fs::exists(scontrol_));
  EXPECT_THAT(
      ReadFile(dir_ / "log"),
      AllOf(HasSubstr("navlab run failed (exit 1)"),
            HasSubstr("sbatch --array=1 '" +
                      (dir_ / "my runs" / "small.slurm.sh").string() + "'")));
}

// The check job: `navlab status`, and `navlab report` only when status says
// every trial is complete; a failed report leaves the check job COMPLETED.
TEST_F(SlurmTaskTest, TheCheckJobRunsNavlabStatusThenTheReport) {
  for (const auto& [status_code, report_code] :
       {std::pair{3, 0}, std::pair{0, 0}, std::pair{0, 2}}) {
    SCOPED_TRACE(fmt::format("status {}, report {}", status_code, report_code));
    fs::remove(args_);
    const fs::path navlab = Stub(
        "navlab", fmt::format("printf '%s\\n' \"$@\" >> {}\n"
                              "[ \"$1\" = status ] && exit {}\nexit {}\n",
                              Quote(args_.string()), status_code, report_code));
    SlurmJob job = Job(navlab);
    fs::create_directories(job.options.script.parent_path());
    std::ofstream(job.options.script) << SlurmScript(job);
    EXPECT_EQ(Shell("bash " + Quote(job.options.script.string()) +
                    " check >/dev/null 2>&1"),
              status_code);
    std::vector<std::string> expected = {"status", job.output.string()};
    if (status_code == 0) {
      expected.insert(expected.end(), {"report", job.output.string()});
    }
    EXPECT_EQ(NavlabArgs(), expected);
  }
}

}  // namespace
}  // namespace navlab
