// Reading and writing safetensors files, the checkpoint format of navlab
// agents (`model.safetensors`), which PyTorch users load directly.
//
// The format (https://github.com/huggingface/safetensors): an 8-byte
// little-endian unsigned header length N, then N bytes of UTF-8 JSON
//
//   {"__metadata__": {"key": "value", ...},
//    "<name>": {"dtype": "F32", "shape": [2, 3], "data_offsets": [0, 24]}, ...}
//
// padded with spaces so that the data starts 8-byte aligned, then the tensors'
// raw little-endian bytes, each contiguous and row-major (C order). Offsets
// count bytes from the start of the data section, which the tensors cover
// without gaps or overlaps.
//
// navlab writes and reads 32-bit floats (dtype F32) only. Outside C++, load a
// file with scripts/safetensors_torch.py (numpy, optionally PyTorch) or with
// the `safetensors` Python package.
//
// Every file navlab writes records a checksum of its data section in the
// metadata: key "navlab.checksum", value "crc32:" and 8 lowercase hex digits,
// the CRC-32 of zlib (Python's zlib.crc32) over the bytes after the header.
// Read() verifies it when present; files without it (older navlab, other
// writers) are read unchecked.
#ifndef NAVLAB_SAFETENSORS_H_
#define NAVLAB_SAFETENSORS_H_

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <map>
#include <span>
#include <string>
#include <vector>

#include "navlab/export.h"

namespace navlab::safetensors {

// The metadata key of the data checksum (see above).
inline constexpr const char* kChecksumKey = "navlab.checksum";

// One tensor to write. `data` holds product(shape) values in row-major order;
// an empty shape is a scalar (one value). An Eigen matrix is column-major
// unless declared Eigen::RowMajor: write a row-major copy, or the transposed
// shape. The caller keeps `data` alive for the duration of Write().
struct TensorView {
  std::string name;
  std::vector<int64_t> shape;
  std::span<const float> data;
};

// Writes `tensors` (as F32, in the order given) and `metadata` plus the data
// checksum (kChecksumKey; a value given for that key is replaced) to `file`,
// atomically: a temporary file beside it is renamed over `file` only when
// complete, so an existing `file` is replaced whole or not at all. Names and
// metadata must be valid UTF-8; tensor names must be non-empty, unique and
// not "__metadata__"; every dimension must be non-negative and
// product(shape) must equal data.size(). Throws navlab::Error naming the file
// (and the tensor, if one is at fault) before anything is written when an
// argument is invalid, and when the file cannot be written.
NAVLAB_API void Write(const std::filesystem::path& file,
                      std::span<const TensorView> tensors,
                      const std::map<std::string, std::string>& metadata = {});

// A safetensors file loaded into memory.
//
// Spans returned by Shape() and Data() stay valid for as long as the File, or
// a File it was moved into, lives. Every error about what a file holds is a
// navlab::UsageError (exit code 2) whose message starts with the file's path:
// the file is bad input to the command that reads it.
class NAVLAB_API File {
 public:
  // Loads and validates `file`: a regular file (a FIFO, device or folder is
  // refused before it is opened, so reading never blocks), the header length
  // against the file size, the JSON syntax, every entry (dtype, shape,
  // offsets; the size of each tensor matches its shape), that the tensors
  // tile the data section exactly, and the checksum if the metadata records
  // one. Throws navlab::UsageError "<file>: <what is wrong>" if the file
  // cannot be read, is not a valid safetensors file, holds a dtype other than
  // F32 or its data does not match its checksum.
  static File Read(const std::filesystem::path& file);

  // The file this was read from, as passed to Read().
  const std::filesystem::path& path() const { return path_; }
  // The "__metadata__" string map; empty if the file has none.
  const std::map<std::string, std::string>& metadata() const {
    return metadata_;
  }

  // Tensor names in the order of their data in the file, which is the order
  // Write() was given them in.
  std::vector<std::string> Names() const;
  bool Contains(const std::string& name) const;

  // The shape and the values (row-major) of tensor `name`. Throw
  // navlab::UsageError naming the file and the tensor if there is no such
  // tensor.
  std::span<const int64_t> Shape(const std::string& name) const;
  std::span<const float> Data(const std::string& name) const;

  // Copies tensor `name` into `out`, checking first that its shape equals
  // `expected_shape` and that `out` has room for exactly that many values.
  // Throws navlab::UsageError naming the file, the tensor and both shapes
  // otherwise, leaving `out` unchanged.
  void CopyTo(const std::string& name, std::span<const int64_t> expected_shape,
              std::span<float> out) const;

  // Checks of what a file holds, for loaders (an agent's Load). Each throws
  // navlab::UsageError naming the file and what differs.
  //
  // The file holds exactly the tensors `names` (in any order): lists the
  // missing and the unexpected ones.
  void ExpectNames(std::span<const std::string> names) const;
  // Tensor `name` exists and has shape `shape`: names both shapes.
  void ExpectShape(const std::string& name,
                   std::span<const int64_t> shape) const;
  // Every value of tensor `name` is finite: names the first NaN or infinity
  // and its index.
  void ExpectFinite(const std::string& name) const;
  // If the metadata holds `key`, its value is `value`: names the key and both
  // values, and says what the key means (`what`, e.g. "the agent plugin").
  // A file without the key passes.
  void ExpectMetadata(const std::string& key, const std::string& value,
                      const std::string& what) const;

 private:
  struct Entry {
    std::string name;
    std::vector<int64_t> shape;
    size_t offset = 0;  // in floats from the start of data_
    size_t size = 0;    // in floats
  };

  File() = default;
  const Entry& Find(const std::string& name) const;

  std::filesystem::path path_;
  std::map<std::string, std::string> metadata_;
  std::vector<Entry> entries_;           // in data order
  std::map<std::string, size_t> index_;  // name -> position in entries_
  std::vector<float> data_;              // the whole data section
};

}  // namespace navlab::safetensors

#endif  // NAVLAB_SAFETENSORS_H_
