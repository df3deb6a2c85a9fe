#include "registry.h"

#include <dlfcn.h>
#include <fcntl.h>
#include <fmt/format.h>
#include <link.h>
#include <poll.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <boost/dll/runtime_symbol_info.hpp>
#include <boost/dll/shared_library.hpp>
#include <cctype>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <set>

#include "config.h"

namespace navlab {

namespace fs = std::filesystem;

std::string LoadFailure::Message() const {
  std::string out = fmt::format("plugin {} refused: {}", file.string(), reason);
  if (!hint.empty()) out += "\n  hint: " + hint;
  return out;
}

PluginLoadError::PluginLoadError(LoadFailure failure)
    : PluginError(failure.Message()), failure_(std::move(failure)) {}

std::vector<fs::path> Registry::DefaultSearchPath() {
  std::vector<fs::path> dirs;
  std::error_code ec;
  const fs::path exe = boost::dll::program_location(ec);
  if (!ec) {
    // bin/navlab -> lib/navlab/plugins, in the build tree and installed.
    dirs.push_back(exe.parent_path().parent_path() / NAVLAB_PLUGIN_SUBDIR);
  }
  if (const char* env = std::getenv("NAVLAB_PLUGIN_PATH")) {
    std::string paths = env;
    size_t start = 0;
    while (start <= paths.size()) {
      const size_t end = std::min(paths.find(':', start), paths.size());
      if (end > start) dirs.emplace_back(paths.substr(start, end - start));
      start = end + 1;
    }
  }
  return dirs;
}

Registry Registry::FindDefault(const std::vector<fs::path>& extra_dirs) {
  Registry registry;
  for (const auto& dir : extra_dirs) {
    std::error_code ec;
    if (!fs::is_directory(dir, ec)) {
      throw UsageError(fmt::format(
          "plugin folder {} {} (given with --plugin-path)\n  hint: "
          "--plugin-path names a folder of navlab_*.so files, e.g. build/lib",
          dir.string(),
          fs::exists(dir, ec) ? "is not a folder" : "does not exist"));
    }
    registry.AddDirectory(dir);
  }
  for (const auto& dir : DefaultSearchPath()) registry.AddDirectory(dir);
  return registry;
}

Registry Registry::LoadDefault(const std::vector<fs::path>& extra_dirs) {
  Registry registry = FindDefault(extra_dirs);
  registry.LoadAll();
  return registry;
}

namespace {

bool IsPluginFileName(const std::string& name) {
  return name.rfind("navlab_", 0) == 0 && name.size() > 10 &&
         name.compare(name.size() - 3, 3, ".so") == 0;
}

// Why an entry that stat() describes as `st` is no plugin file, or "".
std::string NotAFile(const struct stat& st) {
  if (S_ISREG(st.st_mode)) return "";
  if (S_ISDIR(st.st_mode)) return "it is a folder, not a library file";
  if (S_ISFIFO(st.st_mode))
    return "it is a FIFO (named pipe), not a library file";
  return "it is not a regular file (a device or socket)";
}

const char* kRemoveHint =
    "remove it from the plugin folder or replace it with a working build";

}  // namespace

void Registry::AddDirectory(const fs::path& dir) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return;
  std::vector<fs::path> files;
  fs::directory_iterator it(dir, ec);
  if (ec) {
    Skip({dir, "the plugin folder cannot be listed: " + ec.message(), ""},
         true);
    return;
  }
  for (; it != fs::directory_iterator(); it.increment(ec)) {
    if (ec) break;  // the entries so far are kept
    if (IsPluginFileName(it->path().filename().string())) {
      files.push_back(it->path());
    }
  }
  if (ec) {
    Skip({dir, "the plugin folder cannot be listed: " + ec.message(), ""},
         true);
  }
  std::sort(files.begin(), files.end());
  for (const auto& file : files) {
    // stat, not the std::filesystem queries: a symlink loop is an errno here
    struct stat st {};
    if (::stat(file.c_str(), &st) != 0) {
      const int err = errno;
      std::string reason;
      if (err == ELOOP) {
        reason = "it is a symlink loop (too many levels of symbolic links)";
      } else if (err == ENOENT) {
        std::error_code link_ec;
        const fs::path target = fs::read_symlink(file, link_ec);
        reason = link_ec
                     ? "it cannot be opened: " + std::string(std::strerror(err))
                     : fmt::format(
                           "it is a dangling symlink (to {}, which "
                           "does not exist)",
                           target.string());
      } else {
        reason = "it cannot be opened: " + std::string(std::strerror(err));
      }
      Skip({file, reason, kRemoveHint}, true);
      continue;
    }
    if (const std::string reason = NotAFile(st); !reason.empty()) {
      Skip({file, reason, kRemoveHint}, true);
      continue;
    }
    // the same file reached through two folders or links is known once
    const auto device = static_cast<uint64_t>(st.st_dev);
    const auto inode = static_cast<uint64_t>(st.st_ino);
    const bool known = std::any_of(
        candidates_.begin(), candidates_.end(), [&](const Candidate& c) {
          return c.device == device && c.inode == inode;
        });
    if (!known) candidates_.push_back({file, device, inode, false});
  }
}

void Registry::LoadDirectory(const fs::path& dir) {
  AddDirectory(dir);
  LoadAll();
}

void Registry::LoadAll() {
  std::vector<size_t> indices;
  for (size_t i = 0; i < candidates_.size(); ++i) {
    if (!candidates_[i].tried) indices.push_back(i);
  }
  LoadCandidates(indices, true);
}

void Registry::Load(const std::vector<PluginRef>& needed) {
  std::vector<size_t> indices;
  bool all = false;
  for (const PluginRef& ref : needed) {
    if (Find(ref.name) != nullptr) continue;
    const std::string file_name =
        fmt::format("navlab_{}_{}.so", PluginKindName(ref.kind), ref.name);
    bool found = FailureOf(ref.kind, ref.name) != nullptr;
    for (size_t i = 0; i < candidates_.size(); ++i) {
      if (candidates_[i].file.filename() != file_name) continue;
      found = true;
      if (!candidates_[i].tried &&
          std::find(indices.begin(), indices.end(), i) == indices.end()) {
        indices.push_back(i);
      }
    }
    all = all || !found;
  }
  std::sort(indices.begin(), indices.end());  // the order of LoadAll
  LoadCandidates(indices, false);
  for (const PluginRef& ref : needed) {
    // a file named for the plugin that declares another name
    if (Find(ref.name) == nullptr && FailureOf(ref.kind, ref.name) == nullptr) {
      all = true;
    }
  }
  if (all) LoadAll();
}

void Registry::LoadFor(const Experiment& experiment) {
  std::set<std::pair<int, std::string>> seen;
  std::vector<PluginRef> needed;
  auto add = [&](PluginKind kind, const std::string& name) {
    if (seen.emplace(static_cast<int>(kind), name).second) {
      needed.push_back({kind, name});
    }
  };
  auto add_trial = [&](const TrialConfig& t) {
    add(PluginKind::kEnv, t.env.plugin);
    for (const ComponentConfig& e : t.encoders)
      add(PluginKind::kEncoder, e.plugin);
    add(PluginKind::kAgent, t.agent.plugin);
  };
  // an expanded experiment has its trials, an unexpanded one (validate)
  // one trial per group
  for (const TrialConfig& t : experiment.trials) add_trial(t);
  for (const TrialGroup& g : experiment.groups) add_trial(g.first);
  Load(needed);
}

void Registry::Skip(LoadFailure failure, bool report) {
  load_errors_.push_back(std::move(failure));
  if (report && on_skip_) on_skip_(load_errors_.back());
}

const LoadFailure* Registry::FailureOf(PluginKind kind,
                                       const std::string& name) const {
  const std::string file_name =
      fmt::format("navlab_{}_{}.so", PluginKindName(kind), name);
  for (const LoadFailure& f : load_errors_) {
    if (f.file.filename() == file_name) return &f;
  }
  return nullptr;
}

namespace {

std::string EigenVersionString(uint32_t v) {
  return fmt::format("{}.{}.{}", v / 10000, (v / 100) % 100, v % 100);
}

// Checks a plugin's PluginAbi against the host's; throws naming both sides.
void CheckAbi(const fs::path& file, const PluginAbi& abi) {
  const PluginAbi& host = HostAbi();
  auto refuse = [&](const std::string& what, const std::string& plugin_side,
                    const std::string& host_side, const std::string& hint) {
    throw PluginLoadError({file,
                           fmt::format("{} mismatch (plugin: {}, host: {})",
                                       what, plugin_side, host_side),
                           hint});
  };
  const std::string rebuild =
      "rebuild the plugin against this navlab with navlab_add_plugin() "
      "(same compiler and flags as the host)";
  if (abi.magic != kPluginMagic) {
    refuse("entry point", fmt::format("magic {:#x}", abi.magic),
           fmt::format("magic {:#x}", kPluginMagic),
           "the library exports `navlab_plugin` but it is not a navlab "
           "plugin entry point");
  }
  if (abi.api_version != host.api_version) {
    refuse("API version", std::to_string(abi.api_version),
           std::to_string(host.api_version), rebuild);
  }
  if (abi.abi_size != host.abi_size) {
    refuse("PluginAbi size", std::to_string(abi.abi_size),
           std::to_string(host.abi_size), rebuild);
  }
  if (abi.descriptor_size != host.descriptor_size ||
      abi.descriptor_align != host.descriptor_align) {
    refuse("PluginDescriptor size/alignment",
           fmt::format("{}/{}", abi.descriptor_size, abi.descriptor_align),
           fmt::format("{}/{}", host.descriptor_size, host.descriptor_align),
           rebuild);
  }
  if (abi.eigen_version != host.eigen_version) {
    refuse("Eigen version", EigenVersionString(abi.eigen_version),
           EigenVersionString(host.eigen_version), rebuild);
  }
  if (abi.eigen_max_align_bytes != host.eigen_max_align_bytes ||
      abi.eigen_max_static_align_bytes != host.eigen_max_static_align_bytes) {
    refuse("Eigen alignment (EIGEN_MAX_ALIGN_BYTES/EIGEN_MAX_STATIC_ALIGN_BYTES)",
           fmt::format("{}/{}", abi.eigen_max_align_bytes,
                       abi.eigen_max_static_align_bytes),
           fmt::format("{}/{}", host.eigen_max_align_bytes,
                       host.eigen_max_static_align_bytes),
           rebuild);
  }
  const std::string plugin_flags = abi.build_flags ? abi.build_flags : "";
  if (plugin_flags != host.build_flags) {
    refuse("build flags", "\"" + plugin_flags + "\"",
           fmt::format("\"{}\"", host.build_flags), rebuild);
  }
}

// Refuses an entry point that is a data symbol: calling it would jump into
// data. The symbol table says what it is; where it cannot tell, the call
// goes ahead (and the child process of LoadCandidates catches a crash).
void CheckEntryPointIsAFunction(const fs::path& file, void* handle) {
  void* symbol = ::dlsym(handle, kPluginEntryPoint);
  Dl_info info{};
  void* extra = nullptr;
  if (symbol == nullptr ||
      ::dladdr1(symbol, &info, &extra, RTLD_DL_SYMENT) == 0 ||
      extra == nullptr) {
    return;
  }
  const auto* entry = static_cast<const ElfW(Sym)*>(extra);
  const unsigned type = ELF64_ST_TYPE(entry->st_info);
  if (type == STT_FUNC || type == STT_GNU_IFUNC) return;
  throw PluginLoadError(
      {file,
       fmt::format("its entry point `{}` is a data symbol ({}), not a "
                   "function",
                   kPluginEntryPoint,
                   type == STT_OBJECT ? "a variable" : "not code"),
       "export the entry point with NAVLAB_REGISTER_PLUGIN(Describe), which "
       "defines it as a function; no other symbol may have that name"});
}

}  // namespace

const LoadedPlugin& Registry::LoadFile(const fs::path& file) {
  auto library = std::make_shared<boost::dll::shared_library>();
  try {
    library->load(file, boost::dll::load_mode::rtld_now |
                            boost::dll::load_mode::rtld_local);
  } catch (const std::exception& e) {
    throw PluginLoadError(
        {file, fmt::format("it could not be loaded: {}", e.what()),
         "is it a shared library built for this machine, with its "
         "dependencies installed?"});
  }
  if (!library->has(kPluginEntryPoint)) {
    throw PluginLoadError(
        {file, fmt::format("it has no entry point `{}`", kPluginEntryPoint),
         "end the plugin's source with NAVLAB_REGISTER_PLUGIN(Describe)"});
  }
  CheckEntryPointIsAFunction(file, library->native());
  const PluginAbi* abi =
      library->get<const PluginAbi*()>(kPluginEntryPoint)();
  if (abi == nullptr) {
    throw PluginLoadError({file, "its entry point returned null", ""});
  }
  CheckAbi(file, *abi);
  const PluginDescriptor* descriptor = nullptr;
  try {
    descriptor = &abi->descriptor();
  } catch (const std::exception& e) {
    throw PluginLoadError(
        {file, fmt::format("building its descriptor failed: {}", e.what()),
         ""});
  }
  if (descriptor->name.empty()) {
    throw PluginLoadError({file, "its descriptor has no name", ""});
  }
  const bool has_factory =
      (descriptor->kind == PluginKind::kEnv && descriptor->make_env) ||
      (descriptor->kind == PluginKind::kEncoder && descriptor->make_encoder) ||
      (descriptor->kind == PluginKind::kAgent && descriptor->make_agent);
  if (!has_factory) {
    throw PluginLoadError(
        {file,
         fmt::format("plugin `{}` declares kind `{}` but sets no make_{} "
                     "factory",
                     descriptor->name, PluginKindName(descriptor->kind),
                     PluginKindName(descriptor->kind)),
         ""});
  }
  if (auto it = plugins_.find(descriptor->name); it != plugins_.end()) {
    throw DuplicatePluginError(fmt::format(
        "two plugins named `{}`: {} and {}\n  hint: remove one of the files "
        "or rename one plugin",
        descriptor->name, it->second.file.string(), file.string()));
  }
  LoadedPlugin plugin;
  plugin.descriptor = descriptor;
  plugin.file = file;
  plugin.library = library;
  return plugins_.emplace(descriptor->name, std::move(plugin)).first->second;
}

namespace {

// How long one file may take to load in the child before it counts as hung.
constexpr auto kProbeTimeout = std::chrono::seconds(30);
// What is kept of a child's output per file, for the reason.
constexpr size_t kMaxOutput = 16 * 1024;

// The child reports one record per file on its result pipe, in order: "ok"
// '\0', or "refused" '\0' REASON '\0' HINT '\0'. On its output pipe (its
// stdout and stderr) it ends each file's part with kOutputEnd.
constexpr std::string_view kOk = "ok";
constexpr std::string_view kRefused = "refused";
constexpr char kOutputEnd = '\x1e';  // ASCII record separator

void WriteAll(int fd, std::string_view bytes) {
  while (!bytes.empty()) {
    const ssize_t n = ::write(fd, bytes.data(), bytes.size());
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return;
    bytes.remove_prefix(static_cast<size_t>(n));
  }
}

// The child: loads `files` in order into one registry, as the host will,
// reporting each on `result_fd`. It never returns, and leaves by _exit: no
// atexit handler, static destructor or stdio buffer of the parent runs twice,
// and no library is unloaded (which could crash too, after the verdict).
[[noreturn]] void ProbeChild(const std::vector<fs::path>& files, int result_fd,
                             int output_fd) {
  ::dup2(output_fd, STDOUT_FILENO);
  ::dup2(output_fd, STDERR_FILENO);
  auto* registry = new Registry;
  for (const fs::path& file : files) {
    std::string record;
    try {
      registry->LoadFile(file);
      record = std::string(kOk) + '\0';
    } catch (const DuplicatePluginError&) {
      record =
          std::string(kOk) + '\0';  // the file loads; the host says the rest
    } catch (const PluginLoadError& e) {
      record = std::string(kRefused) + '\0' + e.failure().reason + '\0' +
               e.failure().hint + '\0';
    } catch (const std::exception& e) {
      record = std::string(kRefused) + '\0' + e.what() + '\0' + '\0';
    } catch (...) {
      record = std::string(kRefused) + '\0' +
               "loading it threw an unknown exception" + '\0' + '\0';
    }
    WriteAll(result_fd, record);
    std::fflush(nullptr);
    WriteAll(STDERR_FILENO, std::string_view(&kOutputEnd, 1));
  }
  ::_exit(0);
}

// The first lines of what a child printed, for a reason: "" or "; it
// printed: LINE | LINE".
std::string OutputExcerpt(std::string_view output) {
  std::string lines;
  int count = 0;
  while (!output.empty() && count < 3) {
    const size_t end = std::min(output.find('\n'), output.size());
    std::string line(output.substr(0, end));
    output.remove_prefix(std::min(end + 1, output.size()));
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) {
      line.pop_back();
    }
    // blank lines and rules of ===== say nothing
    if (std::none_of(line.begin(), line.end(),
                     [](unsigned char c) { return std::isalnum(c); })) {
      continue;
    }
    lines += (lines.empty() ? "" : " | ") + line;
    ++count;
  }
  if (lines.size() > 300) lines = lines.substr(0, 297) + "...";
  return lines.empty() ? "" : "; it printed: " + lines;
}

const char* kCrashHint =
    "the library's own code failed while it was being loaded, before navlab "
    "could check it (a static constructor, or a library it needs); rebuild it "
    "with navlab_add_plugin(), or remove it from the plugin folder";

// Why the child stopped at a file: it was killed by a signal, exited, hung
// or could not be started.
LoadFailure Stopped(const fs::path& file, const std::string& why,
                    std::string_view output) {
  return LoadFailure{file, why + OutputExcerpt(output), kCrashHint};
}

// One child loading files[start...]: what it reported, how it ended.
struct ProbeRun {
  std::vector<std::optional<LoadFailure>> verdicts;  // one per reported file
  std::vector<std::string> outputs;  // per file, the last one open
  std::string stopped;  // why it stopped before the end; "" if it did not
  bool not_started = false;  // no child (no process or pipe to spare)
};

void CloseFd(int& fd) {
  if (fd >= 0) ::close(fd);
  fd = -1;
}

// Turns the complete records at the front of `buffer` into verdicts.
void TakeRecords(std::string& buffer, const std::vector<fs::path>& files,
                 size_t start, ProbeRun& run) {
  while (true) {
    const size_t status_end = buffer.find('\0');
    if (status_end == std::string::npos) return;
    const std::string_view status(buffer.data(), status_end);
    size_t consumed = status_end + 1;
    const fs::path& file = files[start + run.verdicts.size()];
    if (status == kOk) {
      run.verdicts.emplace_back(std::nullopt);
    } else {
      const size_t reason_end = buffer.find('\0', consumed);
      const size_t hint_end = reason_end == std::string::npos
                                  ? std::string::npos
                                  : buffer.find('\0', reason_end + 1);
      if (hint_end == std::string::npos) return;  // not whole yet
      run.verdicts.emplace_back(LoadFailure{
          file, buffer.substr(consumed, reason_end - consumed),
          buffer.substr(reason_end + 1, hint_end - reason_end - 1)});
      consumed = hint_end + 1;
    }
    buffer.erase(0, consumed);
  }
}

ProbeRun RunProbe(const std::vector<fs::path>& files, size_t start) {
  ProbeRun run;
  run.outputs.emplace_back();
  int result_pipe[2], output_pipe[2];
  if (::pipe2(result_pipe, O_CLOEXEC) != 0) {
    run.not_started = true;
    return run;
  }
  if (::pipe2(output_pipe, O_CLOEXEC) != 0) {
    run.not_started = true;
    ::close(result_pipe[0]);
    ::close(result_pipe[1]);
    return run;
  }
  // what the parent has buffered must not be written by the child too
  std::fflush(nullptr);
  const std::vector<fs::path> rest(
      files.begin() + static_cast<ptrdiff_t>(start), files.end());
  const pid_t pid = ::fork();
  if (pid == 0) {
    ::close(result_pipe[0]);
    ::close(output_pipe[0]);
    ProbeChild(rest, result_pipe[1], output_pipe[1]);
  }
  ::close(result_pipe[1]);
  ::close(output_pipe[1]);
  int result_fd = result_pipe[0], output_fd = output_pipe[0];
  if (pid < 0) {
    run.not_started = true;
    CloseFd(result_fd);
    CloseFd(output_fd);
    return run;
  }

  std::string records;
  auto deadline = std::chrono::steady_clock::now() + kProbeTimeout;
  bool timed_out = false;
  while (result_fd >= 0 || output_fd >= 0) {
    pollfd fds[2];
    nfds_t n = 0;
    if (result_fd >= 0) fds[n++] = {result_fd, POLLIN, 0};
    if (output_fd >= 0) fds[n++] = {output_fd, POLLIN, 0};
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    const int ready =
        left.count() > 0 ? ::poll(fds, n, static_cast<int>(left.count())) : 0;
    if (ready < 0 && errno == EINTR) continue;
    if (ready <= 0) {
      // hung, or poll cannot wait: stop it rather than hang in waitpid
      timed_out = ready == 0;
      ::kill(pid, SIGKILL);
      break;
    }
    for (nfds_t k = 0; k < n; ++k) {
      if (fds[k].revents == 0) continue;
      char buffer[4096];
      const ssize_t got = ::read(fds[k].fd, buffer, sizeof buffer);
      if (got < 0 && errno == EINTR) continue;
      const bool is_result = fds[k].fd == result_fd;
      if (got <= 0) {
        CloseFd(is_result ? result_fd : output_fd);
        continue;
      }
      if (is_result) {
        const size_t before = run.verdicts.size();
        records.append(buffer, static_cast<size_t>(got));
        TakeRecords(records, files, start, run);
        // each file has its own time limit
        if (run.verdicts.size() > before) {
          deadline = std::chrono::steady_clock::now() + kProbeTimeout;
        }
        continue;
      }
      for (const char c : std::string_view(buffer, static_cast<size_t>(got))) {
        if (c == kOutputEnd) {
          run.outputs.emplace_back();
        } else if (run.outputs.back().size() < kMaxOutput) {
          run.outputs.back() += c;
        }
      }
    }
  }
  CloseFd(result_fd);
  CloseFd(output_fd);
  int status = 0;
  pid_t waited;
  do {
    waited = ::waitpid(pid, &status, 0);
  } while (waited < 0 && errno == EINTR);
  if (start + run.verdicts.size() == files.size()) return run;
  if (timed_out) {
    run.stopped = fmt::format("loading it did not finish within {} s (stopped)",
                              kProbeTimeout.count());
  } else if (waited == pid && WIFSIGNALED(status)) {
    const int sig = WTERMSIG(status);
    const char* abbrev = ::sigabbrev_np(sig);
    run.stopped =
        fmt::format("it crashed while being loaded (signal {}{})",
                    abbrev ? fmt::format("SIG{}, ", abbrev) : "", sig);
  } else if (waited == pid && WIFEXITED(status)) {
    run.stopped =
        fmt::format("it ended the process while being loaded (exit code {})",
                    WEXITSTATUS(status));
  } else {
    run.stopped = "the process loading it ended without a word";
  }
  return run;
}

// Tries `files` in a child process, in order, as the host loads them: the
// verdicts in order, nullopt for a file that loads. One child on the common
// path; after a file that ends it (crash, exit, hang), a new one goes on
// with the next file. Where no child can be started (a process limit), the
// files are left to the host, as they were before there was a child.
std::vector<std::optional<LoadFailure>> ProbeFiles(
    const std::vector<fs::path>& files) {
  std::vector<std::optional<LoadFailure>> verdicts;
  while (verdicts.size() < files.size()) {
    const size_t start = verdicts.size();
    ProbeRun run = RunProbe(files, start);
    if (run.not_started) {
      verdicts.resize(files.size());
      break;
    }
    for (auto& v : run.verdicts) verdicts.push_back(std::move(v));
    if (verdicts.size() < files.size()) {
      // the file it was on when it stopped
      const size_t at = verdicts.size() - start;
      const std::string& output =
          at < run.outputs.size() ? run.outputs[at] : run.outputs.back();
      verdicts.emplace_back(
          Stopped(files[verdicts.size()], run.stopped, output));
    }
  }
  return verdicts;
}

}  // namespace

void Registry::LoadCandidates(const std::vector<size_t>& indices, bool report) {
  std::vector<fs::path> files;
  for (size_t i : indices) files.push_back(candidates_[i].file);
  const std::vector<std::optional<LoadFailure>> verdicts = ProbeFiles(files);
  for (size_t k = 0; k < indices.size(); ++k) {
    Candidate& c = candidates_[indices[k]];
    c.tried = true;
    if (verdicts[k]) {
      Skip(*verdicts[k], report);
      continue;
    }
    // it loaded in the child, so it loads here
    try {
      LoadFile(c.file);
    } catch (const DuplicatePluginError&) {
      throw;  // ambiguous names are fatal
    } catch (const PluginLoadError& e) {
      Skip(e.failure(), report);
    }
  }
}

const LoadedPlugin* Registry::Find(const std::string& name) const {
  auto it = plugins_.find(name);
  return it == plugins_.end() ? nullptr : &it->second;
}

const LoadedPlugin& Registry::Get(const std::string& name, PluginKind kind,
                                  const SourceLocation& where) const {
  const LoadedPlugin* plugin = Find(name);
  if (plugin && plugin->descriptor->kind == kind) return *plugin;
  std::vector<std::string> names;
  for (const auto* p : List(kind)) names.push_back(p->descriptor->name);
  const char* kind_name = PluginKindName(kind);
  if (const LoadFailure* failure = plugin ? nullptr : FailureOf(kind, name)) {
    throw ConfigError(
        where, name,
        fmt::format("{} plugin `{}` cannot be loaded from {}: {}", kind_name,
                    name, failure->file.string(), failure->reason),
        failure->hint.empty() ? kRemoveHint : failure->hint);
  }
  if (plugin) {
    throw ConfigError(
        where, name,
        fmt::format("plugin `{}` is an {} plugin, not an {} plugin", name,
                    PluginKindName(plugin->descriptor->kind), kind_name),
        fmt::format("`navlab plugins --kind {}` lists the {} plugins",
                    kind_name, kind_name));
  }
  const std::string near = NearestName(name, names);
  std::string hint =
      near.empty() ? fmt::format("`navlab plugins --kind {}` lists them",
                                 kind_name)
                   : fmt::format("did you mean `{}`?", near);
  if (!load_errors_.empty()) {
    hint += fmt::format(
        " ({} plugin file(s) failed to load; `navlab plugins "
        "--verbose` shows why)",
        load_errors_.size());
  }
  if (std::any_of(candidates_.begin(), candidates_.end(),
                  [](const Candidate& c) { return !c.tried; })) {
    // Load() would have loaded the plugin, or all of them
    throw PluginError(fmt::format(
        "{} plugin `{}` was looked up before it was loaded (a command must "
        "call Registry::Load or LoadFor first)",
        kind_name, name));
  }
  throw ConfigError(where, name,
                    fmt::format("no {} plugin named `{}`", kind_name, name),
                    hint);
}

std::vector<const LoadedPlugin*> Registry::List(
    std::optional<PluginKind> kind) const {
  std::vector<const LoadedPlugin*> out;
  for (const auto& [name, plugin] : plugins_) {
    if (!kind || plugin.descriptor->kind == *kind) out.push_back(&plugin);
  }
  std::stable_sort(out.begin(), out.end(), [](const auto* a, const auto* b) {
    return static_cast<int>(a->descriptor->kind) <
           static_cast<int>(b->descriptor->kind);
  });
  return out;
}

namespace {

// Calls a plugin factory and wraps the result so that the object keeps its
// library loaded: the deleter holds the library handle and runs the
// plugin's destructor before releasing it.
template <typename T, typename Factory, typename Context>
std::shared_ptr<T> Make(const LoadedPlugin& plugin, const Factory& factory,
                        const ParamSet& params, const Context& context) {
  std::unique_ptr<T> object;
  try {
    object = factory(params, context);
  } catch (const ConfigError& e) {
    throw ConfigError(e);  // a copy made here, owned by libnavlab
  } catch (const Error& e) {
    throw PluginError(e.what());
  } catch (const std::exception& e) {
    throw PluginError(fmt::format("plugin `{}` ({}) failed to create an "
                                  "instance: {}",
                                  plugin.descriptor->name,
                                  plugin.file.string(), e.what()));
  } catch (...) {
    throw PluginError(fmt::format(
        "plugin `{}` ({}) failed to create an instance: unknown exception",
        plugin.descriptor->name, plugin.file.string()));
  }
  if (!object) {
    throw PluginError(fmt::format("plugin `{}` ({}) returned no instance",
                                  plugin.descriptor->name,
                                  plugin.file.string()));
  }
  std::shared_ptr<void> library = plugin.library;
  return std::shared_ptr<T>(object.release(),
                            [library](T* p) { delete p; });
}

}  // namespace

std::shared_ptr<Environment> Registry::MakeEnv(const std::string& name,
                                               const ParamSet& params,
                                               const EnvContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kEnv);
  return Make<Environment>(p, p.descriptor->make_env, params, context);
}

std::shared_ptr<ObservationEncoder> Registry::MakeEncoder(
    const std::string& name, const ParamSet& params,
    const EncoderContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kEncoder);
  return Make<ObservationEncoder>(p, p.descriptor->make_encoder, params,
                                  context);
}

std::shared_ptr<Agent> Registry::MakeAgent(const std::string& name,
                                           const ParamSet& params,
                                           const AgentContext& context) const {
  const LoadedPlugin& p = Get(name, PluginKind::kAgent);
  return Make<Agent>(p, p.descriptor->make_agent, params, context);
}

ParamSet ResolvePluginParams(const Registry& registry, const std::string& name,
                             PluginKind kind,
                             const std::map<std::string, UserValue>& user,
                             const SourceLocation& where) {
  const LoadedPlugin& plugin = registry.Get(name, kind, where);
  return ResolveParams(name, plugin.descriptor->params,
                       plugin.descriptor->presets, user);
}

}  // namespace navlab
