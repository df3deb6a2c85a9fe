// A trial's saved state, for resuming an interrupted run bit for bit.
//
// At an episode boundary the runner asks the environment of every phase, each
// encoder and the agent to write everything the rest of the trial depends on
// into a StateWriter: network and target weights, optimiser moments, replay
// buffer, counters, every random stream (Rng::state()). Resuming builds the
// trial's objects afresh from the resolved configuration, then hands each its
// section back through a StateReader; from then on the trial must produce
// the same bits as one that never stopped (the conformance suite checks it
// for every plugin: tests/conformance_test.cc).
//
// Entries are named byte strings; names are the plugin's own (a plugin's
// entries live in a section of their own, so names never collide between
// plugins). The readers check every entry's size and refuse a missing one, so
// a state written by another version of a plugin fails loudly rather than
// resuming wrong.
//
//   void MyAgent::SaveState(StateWriter& out) const {
//     out.Put("steps", steps_);
//     out.PutVector("weights", weights_);
//     out.PutRng("rng", rng_);
//   }
//   void MyAgent::LoadState(const StateReader& in) {
//     in.Get("steps", steps_);
//     in.GetVector("weights", weights_);
//     in.GetRng("rng", rng_);
//   }
//
// Plugins that keep nothing between episodes implement both as empty
// functions; the interfaces' defaults throw NotResumableError, and the
// runner then restarts such a trial from its first episode on resume (the
// results are the same, only the time is lost).
#ifndef NAVLAB_STATE_H_
#define NAVLAB_STATE_H_

#include <cstdint>
#include <cstring>
#include <filesystem>
#include <map>
#include <string>
#include <string_view>
#include <type_traits>
#include <vector>

#include "navlab/error.h"
#include "navlab/export.h"
#include "navlab/random.h"

namespace navlab {

// Thrown by the default SaveState/LoadState of the plugin interfaces.
class NAVLAB_API NotResumableError : public Error {
 public:
  using Error::Error;
};

// Named byte strings, in insertion order.
class NAVLAB_API StateWriter {
 public:
  void PutBytes(std::string_view name, const void* data, size_t size);

  // A trivially copyable value (integers, doubles, bools, enums, PODs).
  template <typename T>
  void Put(std::string_view name, const T& value) {
    static_assert(std::is_trivially_copyable_v<T>);
    PutBytes(name, &value, sizeof value);
  }
  template <typename T>
  void PutVector(std::string_view name, const std::vector<T>& values) {
    static_assert(std::is_trivially_copyable_v<T>);
    PutBytes(name, values.data(), values.size() * sizeof(T));
  }
  // `size` values at `data`.
  template <typename T>
  void PutArray(std::string_view name, const T* data, size_t size) {
    static_assert(std::is_trivially_copyable_v<T>);
    PutBytes(name, data, size * sizeof(T));
  }
  void PutString(std::string_view name, std::string_view value) {
    PutBytes(name, value.data(), value.size());
  }
  void PutRng(std::string_view name, const Rng& rng) { Put(name, rng.state()); }

  struct Entry {
    std::string name;
    std::string bytes;
  };
  const std::vector<Entry>& entries() const { return entries_; }

 private:
  std::vector<Entry> entries_;
};

// Reads the entries of one StateWriter back. `source` names the state in
// errors (the file and the section).
class NAVLAB_API StateReader {
 public:
  StateReader(std::string source, std::vector<StateWriter::Entry> entries);

  bool Has(std::string_view name) const;
  // The entry's bytes; throws Error naming the source if it is missing.
  const std::string& Bytes(std::string_view name) const;

  template <typename T>
  void Get(std::string_view name, T& value) const {
    static_assert(std::is_trivially_copyable_v<T>);
    const std::string& b = Sized(name, sizeof value);
    std::memcpy(&value, b.data(), sizeof value);
  }
  template <typename T>
  T Get(std::string_view name) const {
    T value{};
    Get(name, value);
    return value;
  }
  // Resizes `values` to the stored count.
  template <typename T>
  void GetVector(std::string_view name, std::vector<T>& values) const {
    static_assert(std::is_trivially_copyable_v<T>);
    const std::string& b = Bytes(name);
    if (b.size() % sizeof(T) != 0) SizeError(name, b.size(), sizeof(T), true);
    values.resize(b.size() / sizeof(T));
    if (!b.empty()) std::memcpy(values.data(), b.data(), b.size());
  }
  // Exactly `size` values into `data`.
  template <typename T>
  void GetArray(std::string_view name, T* data, size_t size) const {
    static_assert(std::is_trivially_copyable_v<T>);
    const std::string& b = Sized(name, size * sizeof(T));
    if (size > 0) std::memcpy(data, b.data(), b.size());
  }
  std::string GetString(std::string_view name) const { return Bytes(name); }
  void GetRng(std::string_view name, Rng& rng) const {
    rng.set_state(Get<Rng::State>(name));
  }

  const std::string& source() const { return source_; }

 private:
  const std::string& Sized(std::string_view name, size_t size) const;
  [[noreturn]] void SizeError(std::string_view name, size_t got, size_t want,
                              bool multiple) const;

  std::string source_;
  std::map<std::string, std::string, std::less<>> entries_;
};

// A whole trial's state on disk: named sections ("runner", "agent", "env.0",
// "encoder.1", ...) of StateWriter entries, with a format header and a
// checksum over everything, written atomically.
class NAVLAB_API StateFile {
 public:
  StateWriter& Section(const std::string& name) { return sections_[name]; }
  bool HasSection(const std::string& name) const {
    return sections_.count(name) > 0;
  }
  // A reader of section `name` (throws Error naming the file if missing).
  StateReader Reader(const std::string& name) const;

  // Writes to a temporary file beside `path`, syncs and renames it over
  // `path`: a killed save leaves the previous state whole.
  void Save(const std::filesystem::path& path) const;
  // Throws Error naming the file for a missing, truncated, corrupted (the
  // checksum) or foreign file.
  static StateFile Load(const std::filesystem::path& path);
  // The file's size in bytes after Save, for the progress log.
  static uint64_t SizeOf(const std::filesystem::path& path);

 private:
  std::map<std::string, StateWriter> sections_;
  std::string path_;  // the file it was loaded from, for messages
};

}  // namespace navlab

#endif  // NAVLAB_STATE_H_
