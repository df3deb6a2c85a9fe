#include "report.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <poll.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <boost/dll/runtime_symbol_info.hpp>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <sstream>

#include "navlab/error.h"
#include "run_folder.h"

extern char** environ;

namespace navlab {

namespace fs = std::filesystem;

namespace {

constexpr const char* kDefaultPython = "/usr/bin/python3";
constexpr const char* kPackage = "navlab_report";

// Prints the modules among the report's dependencies that the interpreter
// cannot find, without importing them (fast), and exits 3 if any.
constexpr const char* kImportCheck =
    "import importlib.util, sys\n"
    "missing = [m for m in ('matplotlib', 'numpy', 'scipy', 'pandas')\n"
    "           if importlib.util.find_spec(m) is None]\n"
    "print(' '.join(missing))\n"
    "sys.exit(3 if missing else 0)\n";

std::string Python() {
  const char* env = std::getenv("NAVLAB_PYTHON");
  return env && *env ? env : kDefaultPython;
}

// `value` + ':' + the variable's present value, if it has one.
std::string Prepended(const char* name, const std::string& value) {
  const char* old = std::getenv(name);
  return old && *old ? value + ":" + old : value;
}

struct Child {
  int spawn_error = 0;  // errno of a failed start; 0: it ran
  int exit_code = 0;    // its exit code, or 128 + the signal that ended it
};

// Runs `argv` (argv[0] looked up in PATH when it has no '/') with the
// environment and `env` ("NAME=value" entries replacing those names). Its
// output goes to `out` and `err` as it comes, or its stdout into `capture`.
Child RunChild(const std::vector<std::string>& argv,
               const std::vector<std::string>& env, std::ostream& out,
               std::ostream& err, std::string* capture = nullptr) {
  std::vector<std::string> environment;
  for (char** e = environ; *e; ++e) {
    const std::string entry = *e;
    const std::string name = entry.substr(0, entry.find('='));
    const bool replaced =
        std::any_of(env.begin(), env.end(), [&](const std::string& n) {
          return n.compare(0, name.size() + 1, name + "=") == 0;
        });
    if (!replaced) environment.push_back(entry);
  }
  environment.insert(environment.end(), env.begin(), env.end());
  std::vector<char*> envp, args;
  for (auto& e : environment) envp.push_back(e.data());
  envp.push_back(nullptr);
  std::vector<std::string> argv_copy = argv;
  for (auto& a : argv_copy) args.push_back(a.data());
  args.push_back(nullptr);

  int out_pipe[2], err_pipe[2];
  if (pipe2(out_pipe, O_CLOEXEC) != 0)
    throw Error(fmt::format("pipe: {}", std::strerror(errno)));
  if (pipe2(err_pipe, O_CLOEXEC) != 0) {
    close(out_pipe[0]);
    close(out_pipe[1]);
    throw Error(fmt::format("pipe: {}", std::strerror(errno)));
  }
  posix_spawn_file_actions_t actions;
  posix_spawn_file_actions_init(&actions);
  posix_spawn_file_actions_adddup2(&actions, out_pipe[1], STDOUT_FILENO);
  posix_spawn_file_actions_adddup2(&actions, err_pipe[1], STDERR_FILENO);
  pid_t pid = 0;
  Child child;
  child.spawn_error =
      posix_spawnp(&pid, args[0], &actions, nullptr, args.data(), envp.data());
  posix_spawn_file_actions_destroy(&actions);
  close(out_pipe[1]);
  close(err_pipe[1]);
  if (child.spawn_error != 0) {
    close(out_pipe[0]);
    close(err_pipe[0]);
    return child;
  }
  pollfd fds[2] = {{out_pipe[0], POLLIN, 0}, {err_pipe[0], POLLIN, 0}};
  int open_fds = 2;
  char buffer[4096];
  while (open_fds > 0) {
    if (poll(fds, 2, -1) < 0) {
      if (errno == EINTR) continue;
      break;
    }
    for (int i = 0; i < 2; ++i) {
      if (fds[i].fd < 0 || fds[i].revents == 0) continue;
      const ssize_t n = read(fds[i].fd, buffer, sizeof buffer);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) {
        close(fds[i].fd);
        fds[i].fd = -1;
        --open_fds;
        continue;
      }
      const std::string_view text(buffer, static_cast<size_t>(n));
      if (i == 0 && capture) {
        capture->append(text);
      } else {
        (i == 0 ? out : err) << text << std::flush;
      }
    }
  }
  for (const pollfd& f : fds) {
    if (f.fd >= 0) close(f.fd);
  }
  int status = 0;
  while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
  }
  child.exit_code =
      WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  return child;
}

// Checks that `python` runs and finds the report's dependencies.
void CheckPython(const std::string& python, const std::vector<std::string>& env,
                 std::ostream& err) {
  std::string missing;
  std::ostringstream ignored;
  const Child check =
      RunChild({python, "-c", kImportCheck}, env, ignored, err, &missing);
  if (check.spawn_error != 0) {
    throw UsageError(fmt::format(
        "cannot run {}, the report's Python interpreter: {}\n  hint: {}",
        python, std::strerror(check.spawn_error), kReportPackagesHint));
  }
  std::istringstream words(missing);
  std::string names;
  for (std::string w; words >> w;) names += (names.empty() ? "" : ", ") + w;
  if (check.exit_code == 3 && !names.empty()) {
    throw UsageError(
        fmt::format("the report needs Python packages that {} cannot import: "
                    "{}\n  hint: {}",
                    python, names, kReportPackagesHint));
  }
  if (check.exit_code != 0) {
    throw UsageError(fmt::format(
        "{} did not run a Python check (exit code {}); the report needs Python "
        "3\n  hint: {}",
        python, check.exit_code, kReportPackagesHint));
  }
}

}  // namespace

fs::path ReportOutput(const ReportOptions& options) {
  fs::path out =
      options.output.empty() ? options.run_dir / "report" : options.output;
  out = out.lexically_normal();
  // "DIR/" names DIR: the temporary folder goes beside it
  if (out.filename().empty() && out.has_parent_path()) out = out.parent_path();
  return out;
}

fs::path ReportPackageDir() {
  std::error_code ec;
  const fs::path exe = boost::dll::program_location(ec);
  // bin/navlab -> share/navlab/python, in the build tree and installed.
  const fs::path dir = exe.parent_path().parent_path() / NAVLAB_PYTHON_SUBDIR;
  if (ec || !fs::is_regular_file(dir / kPackage / "__main__.py", ec)) {
    throw UsageError(fmt::format(
        "the report package is missing: no {}\n  hint: build navlab again "
        "(ninja -C build navlab links it into the build tree) or install it "
        "again (cmake --install)",
        (dir / kPackage / "__main__.py").string()));
  }
  return dir;
}

fs::path NavlabExecutable() {
  std::error_code ec;
  const fs::path exe = boost::dll::program_location(ec);
  if (ec)
    throw Error(
        fmt::format("cannot find this program's file: {}", ec.message()));
  const fs::path sibling = exe.parent_path() / "navlab";
  if (exe.filename() != "navlab" && fs::is_regular_file(sibling, ec))
    return sibling;
  return exe;
}

std::string ReportPackageHelp() {
  try {
    const std::vector<std::string> env = {
        "PYTHONPATH=" + Prepended("PYTHONPATH", ReportPackageDir().string())};
    std::string help;
    std::ostringstream ignored;
    const Child child = RunChild({Python(), "-m", kPackage, "--help"}, env,
                                 ignored, ignored, &help);
    if (child.spawn_error != 0 || child.exit_code != 0 || help.empty())
      return "";
    return fmt::format("\nThe report package's options ({} -m {} --help):\n{}",
                       Python(), kPackage, help);
  } catch (const std::exception&) {
    return "";
  }
}

int MakeReport(const ReportOptions& options, std::ostream& out,
               std::ostream& err) {
  namespace rf = run_folder;
  std::error_code ec;
  const fs::path& run_dir = options.run_dir;
  if (!fs::is_regular_file(run_dir / "trials.csv", ec)) {
    throw UsageError(fmt::format(
        "{} is not a navlab run folder (no trials.csv)\n  hint: pass the --out "
        "folder of a navlab run, e.g. navlab report runs/quickstart",
        run_dir.string()));
  }
  // The package writes into a new folder beside the output folder, at the
  // same depth (relative links stay right).
  rf::StagedFolderPolicy policy;
  policy.marker = rf::kReportMarker;
  policy.overwrite = true;  // a report replaces the report it made before
  rf::StagedFolder staged(ReportOutput(options), policy);
  const fs::path& temp = staged.dir();

  const fs::path package = ReportPackageDir();
  std::string plugin_path;
  for (const fs::path& d : options.plugin_dirs) {
    plugin_path += (plugin_path.empty() ? "" : ":") + fs::absolute(d).string();
  }
  std::vector<std::string> env = {
      "PYTHONPATH=" + Prepended("PYTHONPATH", package.string()),
      "PYTHONUNBUFFERED=1"};
  if (!plugin_path.empty()) {
    env.push_back("NAVLAB_PLUGIN_PATH=" +
                  Prepended("NAVLAB_PLUGIN_PATH", plugin_path));
  }
  const std::string python = Python();
  CheckPython(python, env, err);

  // --quiet: the package would name the temporary folder; navlab says
  // where the report is once it has its name
  std::vector<std::string> argv = {
      python,   "-m",          kPackage,   run_dir.string(),
      "--out",  temp.string(), "--navlab", NavlabExecutable().string(),
      "--quiet"};
  argv.insert(argv.end(), options.extra_args.begin(), options.extra_args.end());
  const Child child = RunChild(argv, env, out, err);
  if (child.spawn_error != 0) {
    throw UsageError(fmt::format("cannot run {}: {}\n  hint: {}", python,
                                 std::strerror(child.spawn_error),
                                 kReportPackagesHint));
  }
  if (child.exit_code != 0) return child.exit_code;
  if (!fs::is_regular_file(temp / "index.html", ec)) {
    err << fmt::format(
        "error: the report package ({}) ended without writing "
        "index.html\n",
        (package / kPackage).string());
    return 1;
  }
  rf::WriteReportMarker(temp, run_dir, rf::ListFiles(temp));
  staged.Commit();
  return 0;
}

}  // namespace navlab
