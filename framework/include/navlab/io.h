// Crash-safe file output for the runner and for plugins that save state.
//
// A file is written to a temporary name beside its destination and renamed
// over it only when complete, so a reader (or a killed run) never sees a
// half-written file and an older complete version is never lost.
#ifndef NAVLAB_IO_H_
#define NAVLAB_IO_H_

#include <cstdio>
#include <filesystem>
#include <string>
#include <string_view>

#include "navlab/export.h"

namespace navlab {

// Writes `content` to `path` atomically. Throws navlab::Error naming the file
// on failure.
NAVLAB_API void WriteFileAtomic(const std::filesystem::path& path,
                                std::string_view content);

// Streams a large file to `path` atomically: Write() appends to a temporary
// file, Commit() flushes, syncs and renames it over `path`. Destroying an
// uncommitted writer removes the temporary file and leaves `path` as it was.
class NAVLAB_API AtomicFileWriter {
 public:
  explicit AtomicFileWriter(std::filesystem::path path);
  ~AtomicFileWriter();
  AtomicFileWriter(const AtomicFileWriter&) = delete;
  AtomicFileWriter& operator=(const AtomicFileWriter&) = delete;

  void Write(std::string_view data);
  void Commit();

  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
  std::filesystem::path temp_path_;
  std::FILE* file_ = nullptr;
};

}  // namespace navlab

#endif  // NAVLAB_IO_H_
