#include "navlab/state.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <fstream>

namespace navlab {

namespace fs = std::filesystem;

// --- StateWriter / StateReader --------------------------------------------------

void StateWriter::PutBytes(std::string_view name, const void* data, size_t size) {
  for (const Entry& e : entries_) {
    if (e.name == name) {
      throw Error(fmt::format("state entry `{}` written twice", name));
    }
  }
  entries_.push_back(
      {std::string(name), std::string(static_cast<const char*>(data), size)});
}

StateReader::StateReader(std::string source, std::vector<StateWriter::Entry> entries)
    : source_(std::move(source)) {
  for (auto& e : entries) entries_.emplace(std::move(e.name), std::move(e.bytes));
}

bool StateReader::Has(std::string_view name) const { return entries_.find(name) != entries_.end(); }

const std::string& StateReader::Bytes(std::string_view name) const {
  const auto it = entries_.find(name);
  if (it == entries_.end()) {
    throw Error(fmt::format(
        "{}: no entry `{}` (the state was saved by another version of the "
        "plugin?)\n  hint: resume with the build that started the run, or "
        "start the trial again",
        source_, name));
  }
  return it->second;
}

const std::string& StateReader::Sized(std::string_view name, size_t size) const {
  const std::string& b = Bytes(name);
  if (b.size() != size) SizeError(name, b.size(), size, false);
  return b;
}

void StateReader::SizeError(std::string_view name, size_t got, size_t want,
                            bool multiple) const {
  throw Error(fmt::format(
      "{}: entry `{}` has {} bytes, expected {}{} (the state was saved by "
      "another version of the plugin, or with other parameters?)\n  hint: "
      "resume with the build and experiment file that started the run",
      source_, name, got, multiple ? "a multiple of " : "", want));
}

// --- StateFile ----------------------------------------------------------------------
//
// Layout (little-endian, as the machine stores it: a state is read back on
// the machine, or at least the build, that wrote it):
//   "NAVLSTATE1\n"                               magic and format version
//   u64 sections, then per section:
//     u64 name size, name, u64 entries, then per entry:
//       u64 name size, name, u64 data size, data
//   u64 FNV-1a of every byte before it

namespace {

constexpr std::string_view kMagic = "NAVLSTATE1\n";

// The checksum: FNV-1a (navlab/random.h), continued over the parts.
uint64_t Fnv1a(uint64_t h, const void* data, size_t size) {
  return HashName(std::string_view(static_cast<const char*>(data), size), h);
}
constexpr uint64_t kFnvBasis = kFnvOffsetBasis;

// Writes through stdio while hashing what it writes.
class HashingWriter {
 public:
  HashingWriter(std::FILE* file, const fs::path& path) : file_(file), path_(path) {}
  void Bytes(const void* data, size_t size) {
    hash_ = Fnv1a(hash_, data, size);
    if (size > 0 && std::fwrite(data, 1, size, file_) != size) Fail();
  }
  void U64(uint64_t v) { Bytes(&v, sizeof v); }
  void String(std::string_view s) {
    U64(s.size());
    Bytes(s.data(), s.size());
  }
  void Finish() {
    const uint64_t h = hash_;
    if (std::fwrite(&h, 1, sizeof h, file_) != sizeof h) Fail();
  }
  [[noreturn]] void Fail() const {
    throw Error(fmt::format("cannot write state file {}: {}", path_.string(),
                            std::strerror(errno)));
  }

 private:
  std::FILE* file_;
  const fs::path& path_;
  uint64_t hash_ = kFnvBasis;
};

class Cursor {
 public:
  Cursor(const std::string& data, const std::string& path, size_t pos)
      : data_(data), path_(path), pos_(pos) {}
  uint64_t U64() {
    uint64_t v;
    Need(sizeof v);
    std::memcpy(&v, data_.data() + pos_, sizeof v);
    pos_ += sizeof v;
    return v;
  }
  std::string String() {
    const uint64_t n = U64();
    Need(n);
    std::string s = data_.substr(pos_, n);
    pos_ += n;
    return s;
  }
  size_t pos() const { return pos_; }

 private:
  void Need(uint64_t n) const {
    if (n > data_.size() - pos_) {
      throw Error(fmt::format("state file {} is truncated or corrupted\n  hint: "
                              "remove it to start the trial again",
                              path_));
    }
  }
  const std::string& data_;
  const std::string& path_;
  size_t pos_ = 0;
};

}  // namespace

StateReader StateFile::Reader(const std::string& name) const {
  const auto it = sections_.find(name);
  const std::string source =
      fmt::format("state {}{}", path_.empty() ? "" : path_ + " ", name);
  if (it == sections_.end()) {
    throw Error(fmt::format("{}: no such section", source));
  }
  return StateReader(source, it->second.entries());
}

void StateFile::Save(const fs::path& path) const {
  const fs::path temp = path.parent_path() / ("." + path.filename().string() + ".tmp");
  std::FILE* file = std::fopen(temp.c_str(), "wb");
  if (!file) {
    throw Error(fmt::format("cannot write state file {}: {}", temp.string(),
                            std::strerror(errno)));
  }
  try {
    HashingWriter w(file, temp);
    w.Bytes(kMagic.data(), kMagic.size());
    w.U64(sections_.size());
    for (const auto& [name, section] : sections_) {
      w.String(name);
      w.U64(section.entries().size());
      for (const auto& e : section.entries()) {
        w.String(e.name);
        w.String(e.bytes);
      }
    }
    w.Finish();
    if (std::fflush(file) != 0 || fsync(fileno(file)) != 0) w.Fail();
  } catch (...) {
    std::fclose(file);
    std::remove(temp.c_str());
    throw;
  }
  std::fclose(file);
  if (std::rename(temp.c_str(), path.c_str()) != 0) {
    const int saved = errno;
    std::remove(temp.c_str());
    throw Error(fmt::format("cannot rename state file into place {}: {}",
                            path.string(), std::strerror(saved)));
  }
}

StateFile StateFile::Load(const fs::path& path) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0) {
    throw Error(fmt::format("cannot read state file {}: {}", path.string(),
                            std::strerror(errno)));
  }
  if (!S_ISREG(st.st_mode)) {
    throw Error(fmt::format("state file {} is not a regular file", path.string()));
  }
  // one read of the whole file (a stream iterator reads byte by byte)
  std::ifstream in(path, std::ios::binary);
  std::string data(static_cast<size_t>(st.st_size), '\0');
  in.read(data.data(), static_cast<std::streamsize>(data.size()));
  if (!in || in.gcount() != static_cast<std::streamsize>(data.size())) {
    throw Error(fmt::format("cannot read state file {}: {}", path.string(),
                            std::strerror(errno)));
  }
  const std::string where = path.string();
  if (data.size() < kMagic.size() + 2 * sizeof(uint64_t) ||
      data.compare(0, kMagic.size(), kMagic) != 0) {
    throw Error(fmt::format("{} is not a navlab state file (or is truncated)\n  "
                            "hint: remove it to start the trial again",
                            where));
  }
  uint64_t stored;
  std::memcpy(&stored, data.data() + data.size() - sizeof stored, sizeof stored);
  if (Fnv1a(kFnvBasis, data.data(), data.size() - sizeof stored) != stored) {
    throw Error(fmt::format("state file {} is corrupted (checksum mismatch)\n  "
                            "hint: remove it to start the trial again",
                            where));
  }
  data.resize(data.size() - sizeof stored);
  StateFile out;
  out.path_ = where;
  Cursor c(data, where, kMagic.size());
  const uint64_t sections = c.U64();
  for (uint64_t i = 0; i < sections; ++i) {
    StateWriter& section = out.sections_[c.String()];
    const uint64_t entries = c.U64();
    for (uint64_t j = 0; j < entries; ++j) {
      std::string name = c.String();
      std::string bytes = c.String();
      section.PutBytes(name, bytes.data(), bytes.size());
    }
  }
  if (c.pos() != data.size()) {
    throw Error(fmt::format("state file {} has trailing bytes", where));
  }
  return out;
}

uint64_t StateFile::SizeOf(const fs::path& path) {
  std::error_code ec;
  const auto size = fs::file_size(path, ec);
  return ec ? 0 : static_cast<uint64_t>(size);
}

}  // namespace navlab
