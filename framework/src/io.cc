#include "navlab/io.h"

#include <fmt/format.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstring>

#include "navlab/error.h"

namespace navlab {

namespace fs = std::filesystem;

namespace {

// A temporary name unique within the process and across processes.
fs::path TempPathFor(const fs::path& path) {
  static std::atomic<unsigned> counter{0};
  return path.parent_path() /
         fmt::format(".{}.{}.{}.tmp", path.filename().string(), getpid(),
                     counter.fetch_add(1));
}

[[noreturn]] void Fail(const std::string& what, const fs::path& path) {
  throw Error(fmt::format("cannot {} {}: {}", what, path.string(),
                          std::strerror(errno)));
}

}  // namespace

void WriteFileAtomic(const fs::path& path, std::string_view content) {
  AtomicFileWriter writer(path);
  writer.Write(content);
  writer.Commit();
}

AtomicFileWriter::AtomicFileWriter(fs::path path)
    : path_(std::move(path)), temp_path_(TempPathFor(path_)) {
  file_ = std::fopen(temp_path_.c_str(), "wb");
  if (!file_) Fail("write", temp_path_);
}

AtomicFileWriter::~AtomicFileWriter() {
  if (file_) {
    std::fclose(file_);
    std::error_code ec;
    fs::remove(temp_path_, ec);
  }
}

void AtomicFileWriter::Write(std::string_view data) {
  if (!file_) throw Error("write to a committed file " + path_.string());
  if (std::fwrite(data.data(), 1, data.size(), file_) != data.size()) {
    Fail("write", temp_path_);
  }
}

void AtomicFileWriter::Commit() {
  if (!file_) return;
  if (std::fflush(file_) != 0) Fail("write", temp_path_);
  fsync(fileno(file_));
  std::fclose(file_);
  file_ = nullptr;
  if (std::rename(temp_path_.c_str(), path_.c_str()) != 0) {
    const int saved = errno;
    std::error_code ec;
    fs::remove(temp_path_, ec);
    errno = saved;
    Fail("rename into place", path_);
  }
}

}  // namespace navlab
