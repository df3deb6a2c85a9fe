#include "navlab/safetensors.h"

#include <fcntl.h>
#include <fmt/format.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <memory>
#include <set>
#include <string_view>

#include "navlab/error.h"
#include "navlab/io.h"

namespace navlab::safetensors {

// Tensors are written from and read into memory as they are.
static_assert(std::endian::native == std::endian::little,
              "safetensors data is little-endian");
static_assert(std::numeric_limits<float>::is_iec559 && sizeof(float) == 4,
              "F32 is IEEE 754 binary32");

namespace fs = std::filesystem;

namespace {

constexpr std::string_view kMetadataKey = "__metadata__";
// The reference implementation refuses larger headers too; the limit keeps a
// corrupt length from allocating gigabytes.
constexpr uint64_t kMaxHeaderBytes = 100'000'000;
// Deeper nesting is no valid header; the limit keeps the recursive parser's
// stack small.
constexpr int kMaxJsonDepth = 64;

// A file read that is not what it must be: bad input, exit code 2.
[[noreturn]] void Fail(const fs::path& file, std::string_view what) {
  throw UsageError(fmt::format("{}: {}", file.string(), what));
}

// A file that cannot be written (Write's arguments, I/O): exit code 1.
[[noreturn]] void FailWrite(const fs::path& file, std::string_view what) {
  throw Error(fmt::format("{}: {}", file.string(), what));
}

// CRC-32 as zlib computes it (reflected polynomial 0xEDB88320), so that
// Python checks a file with zlib.crc32. Slicing-by-8: eight bytes per step
// through eight tables (a model file's checksum costs little next to writing
// it; docs/PERFORMANCE.md).
class Crc32 {
 public:
  void Update(std::string_view bytes) {
    const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
    size_t n = bytes.size();
    uint32_t c = state_;
    for (; n >= 8; n -= 8, p += 8) {
      uint32_t lo, hi;
      std::memcpy(&lo, p, 4);  // little-endian, asserted above
      std::memcpy(&hi, p + 4, 4);
      lo ^= c;
      c = kTables[7][lo & 0xFFu] ^ kTables[6][(lo >> 8) & 0xFFu] ^
          kTables[5][(lo >> 16) & 0xFFu] ^ kTables[4][lo >> 24] ^
          kTables[3][hi & 0xFFu] ^ kTables[2][(hi >> 8) & 0xFFu] ^
          kTables[1][(hi >> 16) & 0xFFu] ^ kTables[0][hi >> 24];
    }
    for (; n > 0; --n, ++p) c = kTables[0][(c ^ *p) & 0xFFu] ^ (c >> 8);
    state_ = c;
  }
  uint32_t value() const { return ~state_; }

 private:
  using Tables = std::array<std::array<uint32_t, 256>, 8>;
  static constexpr Tables kTables = [] {
    Tables t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) {
        c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      }
      t[0][i] = c;
    }
    for (size_t k = 1; k < 8; ++k) {
      for (size_t i = 0; i < 256; ++i) {
        t[k][i] = (t[k - 1][i] >> 8) ^ t[0][t[k - 1][i] & 0xFFu];
      }
    }
    return t;
  }();
  uint32_t state_ = 0xFFFFFFFFu;
};

std::string ChecksumValue(uint32_t crc) {
  return fmt::format("crc32:{:08x}", crc);
}

std::string JoinShape(std::span<const int64_t> shape, std::string_view sep) {
  std::string out;
  for (size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) out += sep;
    out += std::to_string(shape[i]);
  }
  return out;
}

std::string FormatShape(std::span<const int64_t> shape) {
  return "[" + JoinShape(shape, ", ") + "]";
}

// Length of the well-formed UTF-8 sequence starting at s[i], or 0 (RFC 3629:
// no overlong forms, no surrogates, nothing above U+10FFFF).
size_t Utf8SequenceLength(std::string_view s, size_t i) {
  const auto byte = [&](size_t k) -> unsigned {
    return i + k < s.size() ? static_cast<unsigned char>(s[i + k]) : 0u;
  };
  const unsigned lead = byte(0);
  if (lead < 0x80) return 1;
  unsigned lo = 0x80, hi = 0xBF;  // range of the second byte
  size_t n = 0;
  if (lead >= 0xC2 && lead <= 0xDF) {
    n = 2;
  } else if (lead >= 0xE0 && lead <= 0xEF) {
    n = 3;
    if (lead == 0xE0) lo = 0xA0;
    if (lead == 0xED) hi = 0x9F;
  } else if (lead >= 0xF0 && lead <= 0xF4) {
    n = 4;
    if (lead == 0xF0) lo = 0x90;
    if (lead == 0xF4) hi = 0x8F;
  } else {
    return 0;
  }
  if (byte(1) < lo || byte(1) > hi) return 0;
  for (size_t k = 2; k < n; ++k) {
    if (byte(k) < 0x80 || byte(k) > 0xBF) return 0;
  }
  return n;
}

bool IsValidUtf8(std::string_view s) {
  for (size_t i = 0; i < s.size();) {
    const size_t n = Utf8SequenceLength(s, i);
    if (n == 0) return false;
    i += n;
  }
  return true;
}

void AppendUtf8(std::string& out, uint32_t cp) {
  const auto put = [&](uint32_t b) { out += static_cast<char>(b); };
  if (cp < 0x80) {
    put(cp);
  } else if (cp < 0x800) {
    put(0xC0 | (cp >> 6));
    put(0x80 | (cp & 0x3F));
  } else if (cp < 0x10000) {
    put(0xE0 | (cp >> 12));
    put(0x80 | ((cp >> 6) & 0x3F));
    put(0x80 | (cp & 0x3F));
  } else {
    put(0xF0 | (cp >> 18));
    put(0x80 | ((cp >> 12) & 0x3F));
    put(0x80 | ((cp >> 6) & 0x3F));
    put(0x80 | (cp & 0x3F));
  }
}

// Appends `s` (valid UTF-8) as a JSON string literal. Non-ASCII characters
// are written as they are, which JSON allows.
void AppendJsonString(std::string& out, std::string_view s) {
  out += '"';
  for (const char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\b':
        out += "\\b";
        break;
      case '\f':
        out += "\\f";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      case '\t':
        out += "\\t";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += fmt::format("\\u{:04x}", static_cast<unsigned char>(c));
        } else {
          out += c;
        }
    }
  }
  out += '"';
}

// A parsed JSON value. Only what a safetensors header needs is kept: integers
// exactly, other numbers as a kind only.
struct Json {
  enum class Kind { kNull, kBool, kInteger, kNumber, kString, kArray, kObject };
  struct Member;

  Kind kind = Kind::kNull;
  int64_t integer = 0;         // kInteger
  std::string string;          // kString
  std::vector<Json> array;     // kArray
  std::vector<Member> object;  // kObject, in file order, keys unique

  // The member named `key` of an object, or null.
  const Json* Find(std::string_view key) const;
};

struct Json::Member {
  std::string key;
  Json value;
};

const Json* Json::Find(std::string_view key) const {
  for (const Member& m : object) {
    if (m.key == key) return &m.value;
  }
  return nullptr;
}

std::string_view KindName(Json::Kind kind) {
  switch (kind) {
    case Json::Kind::kNull:
      return "null";
    case Json::Kind::kBool:
      return "a boolean";
    case Json::Kind::kInteger:
      return "an integer";
    case Json::Kind::kNumber:
      return "a number";
    case Json::Kind::kString:
      return "a string";
    case Json::Kind::kArray:
      return "an array";
    case Json::Kind::kObject:
      return "an object";
  }
  return "?";
}

// A strict RFC 8259 parser (UTF-8 only, no duplicate keys). Errors name the
// file and the file offset of the offending byte.
class JsonParser {
 public:
  // `base` is the offset of `text` in `file`.
  JsonParser(const fs::path& file, std::string_view text, size_t base)
      : file_(file), text_(text), base_(base) {}

  Json ParseDocument() {
    SkipWhitespace();
    Json value = ParseValue(0);
    SkipWhitespace();
    if (pos_ != text_.size())
      Fail("unexpected characters after the JSON value");
    return value;
  }

 private:
  [[noreturn]] void Fail(std::string_view what) const {
    throw UsageError(
        fmt::format("{}: malformed JSON header at file offset {}: {}",
                    file_.string(), base_ + pos_, what));
  }

  // The next byte, or -1 at the end.
  int Peek() const {
    return pos_ < text_.size() ? static_cast<unsigned char>(text_[pos_]) : -1;
  }
  static bool IsDigit(int c) { return c >= '0' && c <= '9'; }

  void SkipWhitespace() {
    for (int c = Peek(); c == ' ' || c == '\t' || c == '\n' || c == '\r';
         c = Peek()) {
      ++pos_;
    }
  }

  std::string DescribeNext() const {
    const int c = Peek();
    if (c < 0) return "the end of the header";
    if (c > 0x20 && c < 0x7F) return fmt::format("'{}'", static_cast<char>(c));
    return fmt::format("byte 0x{:02x}", c);
  }

  Json ParseValue(int depth) {
    Json v;
    const int c = Peek();
    if (c == '{') {
      ParseObject(v, depth);
    } else if (c == '[') {
      ParseArray(v, depth);
    } else if (c == '"') {
      v.kind = Json::Kind::kString;
      v.string = ParseString();
    } else if (c == '-' || IsDigit(c)) {
      ParseNumber(v);
    } else if (c == 't' || c == 'f') {
      ParseLiteral(c == 't' ? "true" : "false");
      v.kind = Json::Kind::kBool;
    } else if (c == 'n') {
      ParseLiteral("null");
    } else {
      Fail("expected a value, found " + DescribeNext());
    }
    return v;
  }

  void ParseLiteral(std::string_view literal) {
    if (text_.substr(pos_, literal.size()) != literal) {
      Fail("expected a value, found " + DescribeNext());
    }
    pos_ += literal.size();
  }

  void ParseObject(Json& v, int depth) {
    if (depth >= kMaxJsonDepth) Fail("nested too deeply");
    v.kind = Json::Kind::kObject;
    ++pos_;
    SkipWhitespace();
    if (Peek() == '}') {
      ++pos_;
      return;
    }
    std::set<std::string> keys;
    while (true) {
      SkipWhitespace();
      if (Peek() != '"') Fail("expected a string key, found " + DescribeNext());
      const size_t key_pos = pos_;
      std::string key = ParseString();
      if (!keys.insert(key).second) {
        pos_ = key_pos;
        Fail(fmt::format("duplicate key \"{}\"", key));
      }
      SkipWhitespace();
      if (Peek() != ':')
        Fail("expected ':' after a key, found " + DescribeNext());
      ++pos_;
      SkipWhitespace();
      Json value = ParseValue(depth + 1);
      v.object.push_back({std::move(key), std::move(value)});
      SkipWhitespace();
      const int c = Peek();
      ++pos_;
      if (c == '}') return;
      if (c != ',') {
        --pos_;
        Fail("expected ',' or '}' in an object, found " + DescribeNext());
      }
    }
  }

  void ParseArray(Json& v, int depth) {
    if (depth >= kMaxJsonDepth) Fail("nested too deeply");
    v.kind = Json::Kind::kArray;
    ++pos_;
    SkipWhitespace();
    if (Peek() == ']') {
      ++pos_;
      return;
    }
    while (true) {
      SkipWhitespace();
      v.array.push_back(ParseValue(depth + 1));
      SkipWhitespace();
      const int c = Peek();
      ++pos_;
      if (c == ']') return;
      if (c != ',') {
        --pos_;
        Fail("expected ',' or ']' in an array, found " + DescribeNext());
      }
    }
  }

  // Only integers are kept; a fraction, an exponent or a value outside int64
  // makes a kNumber, which no header field accepts.
  void ParseNumber(Json& v) {
    const bool negative = Peek() == '-';
    if (negative) ++pos_;
    if (!IsDigit(Peek())) Fail("expected a digit, found " + DescribeNext());
    uint64_t magnitude = 0;
    bool overflow = false;
    if (Peek() == '0') {
      ++pos_;  // no leading zeros: "01" ends the number after the 0
    } else {
      while (IsDigit(Peek())) {
        const auto digit = static_cast<uint64_t>(Peek() - '0');
        overflow = overflow || magnitude > (UINT64_MAX - digit) / 10;
        if (!overflow) magnitude = magnitude * 10 + digit;
        ++pos_;
      }
    }
    bool integral = true;
    if (Peek() == '.') {
      ++pos_;
      if (!IsDigit(Peek())) Fail("expected a digit after '.'");
      while (IsDigit(Peek())) ++pos_;
      integral = false;
    }
    if (Peek() == 'e' || Peek() == 'E') {
      ++pos_;
      if (Peek() == '+' || Peek() == '-') ++pos_;
      if (!IsDigit(Peek())) Fail("expected a digit in the exponent");
      while (IsDigit(Peek())) ++pos_;
      integral = false;
    }
    v.kind = Json::Kind::kNumber;
    constexpr auto kMax = static_cast<uint64_t>(INT64_MAX);
    if (!integral || overflow) return;
    if (!negative && magnitude <= kMax) {
      v.kind = Json::Kind::kInteger;
      v.integer = static_cast<int64_t>(magnitude);
    } else if (negative && magnitude <= kMax + 1) {
      v.kind = Json::Kind::kInteger;
      v.integer =
          magnitude == kMax + 1 ? INT64_MIN : -static_cast<int64_t>(magnitude);
    }
  }

  std::string ParseString() {
    ++pos_;  // the opening quote
    std::string out;
    while (true) {
      const int c = Peek();
      if (c < 0) Fail("unterminated string");
      if (c == '"') {
        ++pos_;
        return out;
      }
      if (c == '\\') {
        ParseEscape(out);
      } else if (c < 0x20) {
        Fail(fmt::format("control character 0x{:02x} in a string", c));
      } else {
        const size_t n = Utf8SequenceLength(text_, pos_);
        if (n == 0) Fail("invalid UTF-8 in a string");
        out.append(text_.substr(pos_, n));
        pos_ += n;
      }
    }
  }

  void ParseEscape(std::string& out) {
    const size_t start = pos_;
    ++pos_;  // the backslash
    const int c = Peek();
    ++pos_;
    switch (c) {
      case '"':
        out += '"';
        break;
      case '\\':
        out += '\\';
        break;
      case '/':
        out += '/';
        break;
      case 'b':
        out += '\b';
        break;
      case 'f':
        out += '\f';
        break;
      case 'n':
        out += '\n';
        break;
      case 'r':
        out += '\r';
        break;
      case 't':
        out += '\t';
        break;
      case 'u': {
        uint32_t cp = ParseHex4();
        if (cp >= 0xD800 && cp <= 0xDBFF) {
          // a high surrogate: a low one must follow
          uint32_t low = 0;
          if (text_.substr(pos_, 2) == "\\u") {
            pos_ += 2;
            low = ParseHex4();
          }
          if (low < 0xDC00 || low > 0xDFFF) {
            pos_ = start;
            Fail("unpaired surrogate in a \\u escape");
          }
          cp = 0x10000 + ((cp - 0xD800) << 10) + (low - 0xDC00);
        } else if (cp >= 0xDC00 && cp <= 0xDFFF) {
          pos_ = start;
          Fail("unpaired surrogate in a \\u escape");
        }
        AppendUtf8(out, cp);
        break;
      }
      default:
        pos_ = start;
        Fail("invalid escape sequence in a string");
    }
  }

  uint32_t ParseHex4() {
    uint32_t value = 0;
    for (int k = 0; k < 4; ++k) {
      const int c = Peek();
      uint32_t digit = 0;
      if (c >= '0' && c <= '9') {
        digit = static_cast<uint32_t>(c - '0');
      } else if (c >= 'a' && c <= 'f') {
        digit = static_cast<uint32_t>(c - 'a' + 10);
      } else if (c >= 'A' && c <= 'F') {
        digit = static_cast<uint32_t>(c - 'A' + 10);
      } else {
        Fail("expected 4 hex digits after \\u");
      }
      value = value * 16 + digit;
      ++pos_;
    }
    return value;
  }

  const fs::path& file_;
  std::string_view text_;
  size_t base_;
  size_t pos_ = 0;
};

// One tensor entry of a header, checked on its own.
struct RawEntry {
  std::string name;
  std::vector<int64_t> shape;
  uint64_t begin = 0;  // bytes from the start of the data section
  uint64_t end = 0;
};

RawEntry ParseEntry(const fs::path& file, const std::string& name,
                    const Json& v, uint64_t data_size) {
  const auto fail = [&](std::string_view what) {
    Fail(file, fmt::format("tensor \"{}\": {}", name, what));
  };
  if (v.kind != Json::Kind::kObject) {
    fail(fmt::format("expected an object, found {}", KindName(v.kind)));
  }
  const Json* dtype = v.Find("dtype");
  const Json* shape = v.Find("shape");
  const Json* offsets = v.Find("data_offsets");
  if (!dtype || !shape || !offsets) {
    fail(fmt::format("missing \"{}\"", !dtype   ? "dtype"
                                       : !shape ? "shape"
                                                : "data_offsets"));
  }
  if (dtype->kind != Json::Kind::kString) {
    fail(fmt::format("\"dtype\" must be a string, found {}",
                     KindName(dtype->kind)));
  }
  if (dtype->string != "F32") {
    fail(fmt::format("dtype \"{}\" is not supported (navlab reads F32 only)",
                     dtype->string));
  }

  RawEntry e;
  e.name = name;
  bool too_large = false;
  uint64_t count = 1;
  if (shape->kind != Json::Kind::kArray) {
    fail("\"shape\" must be an array of non-negative integers");
  }
  for (const Json& d : shape->array) {
    if (d.kind != Json::Kind::kInteger || d.integer < 0) {
      fail("\"shape\" must be an array of non-negative integers");
    }
    e.shape.push_back(d.integer);
    too_large =
        too_large ||
        __builtin_mul_overflow(count, static_cast<uint64_t>(d.integer), &count);
  }
  too_large = too_large || __builtin_mul_overflow(count, 4, &count);

  const auto offset = [&](size_t i) -> uint64_t {
    const Json& o = offsets->array[i];
    if (o.kind != Json::Kind::kInteger || o.integer < 0) {
      fail("\"data_offsets\" must be [begin, end], non-negative integers");
    }
    return static_cast<uint64_t>(o.integer);
  };
  if (offsets->kind != Json::Kind::kArray || offsets->array.size() != 2) {
    fail("\"data_offsets\" must be [begin, end], non-negative integers");
  }
  e.begin = offset(0);
  e.end = offset(1);
  if (e.begin > e.end) {
    fail(fmt::format("data_offsets [{}, {}] end before they begin", e.begin,
                     e.end));
  }
  if (too_large)
    fail(fmt::format("shape {} is too large", FormatShape(e.shape)));
  if (e.end - e.begin != count) {
    fail(fmt::format(
        "data_offsets [{}, {}] hold {} bytes, but shape {} of F32 "
        "needs {}",
        e.begin, e.end, e.end - e.begin, FormatShape(e.shape), count));
  }
  if (e.end > data_size) {
    fail(
        fmt::format("data_offsets [{}, {}] reach beyond the {}-byte data "
                    "section (is the file truncated?)",
                    e.begin, e.end, data_size));
  }
  return e;
}

// Why a file of mode `mode` is refused.
std::string NotARegularFile(mode_t mode) {
  const char* what = S_ISFIFO(mode)   ? "a FIFO (named pipe)"
                     : S_ISDIR(mode)  ? "a folder"
                     : S_ISCHR(mode)  ? "a character device"
                     : S_ISBLK(mode)  ? "a block device"
                     : S_ISSOCK(mode) ? "a socket"
                                      : "not a regular file";
  return fmt::format("{}, not a regular file: refused without reading it",
                     what);
}

struct FileCloser {
  void operator()(std::FILE* f) const { std::fclose(f); }
};

void ReadExactly(std::FILE* f, const fs::path& file, void* out, size_t size) {
  if (size == 0) return;
  if (std::fread(out, 1, size, f) != size) {
    if (std::ferror(f))
      Fail(file, fmt::format("read error: {}", std::strerror(errno)));
    Fail(file, "unexpected end of file (did it change while being read?)");
  }
}

}  // namespace

void Write(const fs::path& file, std::span<const TensorView> tensors,
           const std::map<std::string, std::string>& user_metadata) {
  // Everything is checked and the header built before the file is opened, so
  // bad arguments leave no trace on disk.
  Crc32 crc;
  for (const TensorView& t : tensors) {
    crc.Update(std::string_view(reinterpret_cast<const char*>(t.data.data()),
                                t.data.size_bytes()));
  }
  std::map<std::string, std::string> metadata = user_metadata;
  metadata[kChecksumKey] = ChecksumValue(crc.value());
  std::string header = "{";
  AppendJsonString(header, kMetadataKey);
  header += ":{";
  bool first = true;
  for (const auto& [key, value] : metadata) {
    if (!IsValidUtf8(key)) FailWrite(file, "a metadata key is not valid UTF-8");
    if (!IsValidUtf8(value)) {
      FailWrite(
          file,
          fmt::format("metadata \"{}\": the value is not valid UTF-8", key));
    }
    if (!first) header += ',';
    first = false;
    AppendJsonString(header, key);
    header += ':';
    AppendJsonString(header, value);
  }
  header += '}';

  std::set<std::string_view> names;
  uint64_t offset = 0;
  for (size_t i = 0; i < tensors.size(); ++i) {
    const TensorView& t = tensors[i];
    if (t.name.empty())
      FailWrite(file, fmt::format("tensor #{} has an empty name", i));
    if (!IsValidUtf8(t.name)) {
      FailWrite(file,
                fmt::format("the name of tensor #{} is not valid UTF-8", i));
    }
    if (t.name == kMetadataKey) {
      FailWrite(file,
                fmt::format("tensor #{} may not be named \"{}\", which holds "
                            "the metadata",
                            i, kMetadataKey));
    }
    if (!names.insert(t.name).second) {
      FailWrite(file, fmt::format("two tensors are named \"{}\"", t.name));
    }
    uint64_t count = 1;
    bool too_large = false;
    for (const int64_t d : t.shape) {
      if (d < 0) {
        FailWrite(file,
                  fmt::format("tensor \"{}\": negative dimension in shape {}",
                              t.name, FormatShape(t.shape)));
      }
      too_large = too_large || __builtin_mul_overflow(
                                   count, static_cast<uint64_t>(d), &count);
    }
    if (too_large || count != t.data.size()) {
      FailWrite(file,
                fmt::format("tensor \"{}\": shape {} has {} values, but {} "
                            "were given",
                            t.name, FormatShape(t.shape),
                            too_large ? "too many" : std::to_string(count),
                            t.data.size()));
    }
    if (header.size() > 1) header += ',';
    AppendJsonString(header, t.name);
    const uint64_t end = offset + t.data.size_bytes();
    header +=
        fmt::format(R"(:{{"dtype":"F32","shape":[{}],"data_offsets":[{},{}]}})",
                    JoinShape(t.shape, ","), offset, end);
    offset = end;
  }
  header += '}';
  // Spaces up to a multiple of 8: after the 8-byte length, the data then
  // starts 8-byte aligned, so a reader can map it without copying.
  header.append((8 - header.size() % 8) % 8, ' ');

  const uint64_t header_size = header.size();
  char length[sizeof header_size];
  std::memcpy(length, &header_size, sizeof header_size);
  try {
    AtomicFileWriter writer(file);
    writer.Write(std::string_view(length, sizeof length));
    writer.Write(header);
    for (const TensorView& t : tensors) {
      // an empty span's data() may be null, which fwrite must not get
      if (t.data.empty()) continue;
      writer.Write(std::string_view(
          reinterpret_cast<const char*>(t.data.data()), t.data.size_bytes()));
    }
    writer.Commit();
  } catch (const Error& e) {
    FailWrite(file, e.what());
  }
}

File File::Read(const fs::path& file) {
  // Opening a FIFO for reading blocks until a writer comes, and a device may
  // never end: only a regular file is opened, and without blocking in case
  // it was swapped for something else since stat().
  struct stat st {};
  if (::stat(file.c_str(), &st) != 0) {
    Fail(file, fmt::format("cannot open: {}", std::strerror(errno)));
  }
  if (!S_ISREG(st.st_mode)) Fail(file, NotARegularFile(st.st_mode));
  const int fd = ::open(file.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) Fail(file, fmt::format("cannot open: {}", std::strerror(errno)));
  std::unique_ptr<std::FILE, FileCloser> f(::fdopen(fd, "rb"));
  if (!f) {
    ::close(fd);
    Fail(file, fmt::format("cannot open: {}", std::strerror(errno)));
  }
  if (fstat(fd, &st) != 0) {
    Fail(file, fmt::format("cannot stat: {}", std::strerror(errno)));
  }
  if (!S_ISREG(st.st_mode)) Fail(file, NotARegularFile(st.st_mode));
  const auto file_size = static_cast<uint64_t>(st.st_size);

  uint64_t header_size = 0;
  if (file_size < sizeof header_size) {
    Fail(file, fmt::format("not a safetensors file: {} bytes, fewer than the "
                           "8-byte header length",
                           file_size));
  }
  ReadExactly(f.get(), file, &header_size, sizeof header_size);
  const uint64_t rest = file_size - sizeof header_size;
  if (header_size > rest) {
    Fail(file, fmt::format("header length {} exceeds the {} bytes that follow "
                           "it: the file is truncated or not a safetensors "
                           "file",
                           header_size, rest));
  }
  if (header_size > kMaxHeaderBytes) {
    Fail(file, fmt::format("header length {} is over the limit of {} bytes",
                           header_size, kMaxHeaderBytes));
  }
  std::string header(header_size, '\0');
  ReadExactly(f.get(), file, header.data(), header.size());
  const Json root =
      JsonParser(file, header, sizeof header_size).ParseDocument();
  if (root.kind != Json::Kind::kObject) {
    Fail(file, fmt::format("the JSON header is {}, not an object",
                           KindName(root.kind)));
  }

  File result;
  result.path_ = file;
  const uint64_t data_size = rest - header_size;
  std::vector<RawEntry> raw;
  for (const Json::Member& m : root.object) {
    if (m.key != kMetadataKey) {
      raw.push_back(ParseEntry(file, m.key, m.value, data_size));
      continue;
    }
    if (m.value.kind != Json::Kind::kObject) {
      Fail(file, fmt::format("\"{}\" must be an object, found {}", kMetadataKey,
                             KindName(m.value.kind)));
    }
    for (const Json::Member& item : m.value.object) {
      if (item.value.kind != Json::Kind::kString) {
        Fail(file,
             fmt::format("\"{}\" must map strings to strings, but "
                         "\"{}\" is {}",
                         kMetadataKey, item.key, KindName(item.value.kind)));
      }
      result.metadata_.emplace(item.key, item.value.string);
    }
  }

  // The tensors must tile the data section: no overlaps, no gaps. Stable, so
  // empty tensors at one offset keep their header order.
  std::stable_sort(
      raw.begin(), raw.end(), [](const RawEntry& a, const RawEntry& b) {
        return a.begin != b.begin ? a.begin < b.begin : a.end < b.end;
      });
  uint64_t covered = 0;
  for (size_t i = 0; i < raw.size(); ++i) {
    const RawEntry& e = raw[i];
    if (e.begin < covered) {
      const RawEntry& prev = raw[i - 1];
      Fail(file, fmt::format("tensors \"{}\" (bytes {}..{}) and \"{}\" (bytes "
                             "{}..{}) overlap",
                             prev.name, prev.begin, prev.end, e.name, e.begin,
                             e.end));
    }
    if (e.begin > covered) {
      Fail(file, fmt::format("bytes {}..{} of the data section belong to no "
                             "tensor",
                             covered, e.begin));
    }
    covered = e.end;
  }
  if (covered != data_size) {
    Fail(file, fmt::format("bytes {}..{} of the data section belong to no "
                           "tensor",
                           covered, data_size));
  }

  // Every size is a multiple of 4 and they add up to data_size, so all
  // offsets are whole floats.
  result.data_.resize(data_size / sizeof(float));
  ReadExactly(f.get(), file, result.data_.data(), data_size);
  if (const auto it = result.metadata_.find(kChecksumKey);
      it != result.metadata_.end()) {
    Crc32 crc;
    crc.Update(std::string_view(
        reinterpret_cast<const char*>(result.data_.data()), data_size));
    const std::string actual = ChecksumValue(crc.value());
    const std::string& recorded = it->second;
    const bool well_formed =
        recorded.size() == actual.size() && recorded.rfind("crc32:", 0) == 0 &&
        recorded.find_first_not_of("0123456789abcdef", 6) == std::string::npos;
    if (!well_formed) {
      Fail(file, fmt::format("metadata \"{}\" is \"{}\", not \"crc32:\" and 8 "
                             "hex digits: the file is damaged or was written "
                             "by a newer navlab",
                             kChecksumKey, recorded));
    }
    if (recorded != actual) {
      Fail(file, fmt::format("the data does not match its checksum (metadata "
                             "\"{}\" records {}, the data has {}): the file "
                             "is damaged\n  hint: it changed after navlab "
                             "wrote it; take an intact copy or another "
                             "checkpoint",
                             kChecksumKey, recorded, actual));
    }
  }
  for (RawEntry& e : raw) {
    result.index_.emplace(e.name, result.entries_.size());
    result.entries_.push_back({std::move(e.name), std::move(e.shape),
                               e.begin / sizeof(float),
                               (e.end - e.begin) / sizeof(float)});
  }
  return result;
}

std::vector<std::string> File::Names() const {
  std::vector<std::string> names;
  names.reserve(entries_.size());
  for (const Entry& e : entries_) names.push_back(e.name);
  return names;
}

bool File::Contains(const std::string& name) const {
  return index_.contains(name);
}

const File::Entry& File::Find(const std::string& name) const {
  const auto it = index_.find(name);
  if (it != index_.end()) return entries_[it->second];
  // list some names: a typo or a wrong prefix is then obvious
  constexpr size_t kShown = 8;
  std::string known;
  for (size_t i = 0; i < entries_.size() && i < kShown; ++i) {
    known += fmt::format("{}\"{}\"", i > 0 ? ", " : "", entries_[i].name);
  }
  if (entries_.size() > kShown) {
    known += fmt::format(" and {} more", entries_.size() - kShown);
  }
  Fail(path_, fmt::format("no tensor named \"{}\" (the file has {})", name,
                          entries_.empty() ? "no tensors" : known));
}

std::span<const int64_t> File::Shape(const std::string& name) const {
  return Find(name).shape;
}

std::span<const float> File::Data(const std::string& name) const {
  const Entry& e = Find(name);
  return std::span<const float>(data_).subspan(e.offset, e.size);
}

void File::CopyTo(const std::string& name,
                  std::span<const int64_t> expected_shape,
                  std::span<float> out) const {
  ExpectShape(name, expected_shape);
  const Entry& e = Find(name);
  if (out.size() != e.size) {
    Fail(path_, fmt::format("tensor \"{}\" has {} values, but the destination "
                            "holds {}",
                            name, e.size, out.size()));
  }
  const auto data = std::span<const float>(data_).subspan(e.offset, e.size);
  std::copy(data.begin(), data.end(), out.begin());
}

void File::ExpectNames(std::span<const std::string> names) const {
  const std::set<std::string> expected(names.begin(), names.end());
  std::vector<std::string> missing, unexpected;
  for (const std::string& name : names) {
    if (!Contains(name)) missing.push_back(name);
  }
  for (const Entry& e : entries_) {
    if (!expected.contains(e.name)) unexpected.push_back(e.name);
  }
  if (missing.empty() && unexpected.empty()) return;
  // every name: a list cut short would hide the one that explains it
  const auto list = [](const std::vector<std::string>& v) {
    std::string out;
    for (const std::string& name : v) {
      out += fmt::format("{}\"{}\"", out.empty() ? "" : ", ", name);
    }
    return out;
  };
  std::string what;
  if (!missing.empty()) {
    what +=
        fmt::format("{} missing tensor(s): {}", missing.size(), list(missing));
  }
  if (!unexpected.empty()) {
    what +=
        fmt::format("{}{} unexpected tensor(s): {}", what.empty() ? "" : "; ",
                    unexpected.size(), list(unexpected));
  }
  Fail(path_, fmt::format("the tensors are not the {} expected: {}\n  hint: "
                          "the file was saved by another network (kind or "
                          "size) than the one loading it",
                          names.size(), what));
}

void File::ExpectShape(const std::string& name,
                       std::span<const int64_t> shape) const {
  const Entry& e = Find(name);
  if (!std::ranges::equal(e.shape, shape)) {
    Fail(path_, fmt::format("tensor \"{}\" has shape {}, expected {}", name,
                            FormatShape(e.shape), FormatShape(shape)));
  }
}

void File::ExpectFinite(const std::string& name) const {
  const std::span<const float> values = Data(name);
  const auto bad = std::find_if(values.begin(), values.end(),
                                [](float v) { return !std::isfinite(v); });
  if (bad == values.end()) return;
  const auto count = std::count_if(bad, values.end(),
                                   [](float v) { return !std::isfinite(v); });
  Fail(path_,
       fmt::format("tensor \"{}\" holds {} at index {} ({} of its {} "
                   "values are not finite)\n  hint: the training "
                   "diverged before this was saved, or the file was "
                   "altered; take an earlier checkpoint",
                   name, *bad, bad - values.begin(), count, values.size()));
}

void File::ExpectMetadata(const std::string& key, const std::string& value,
                          const std::string& what) const {
  const auto it = metadata_.find(key);
  if (it == metadata_.end() || it->second == value) return;
  Fail(path_, fmt::format("metadata \"{}\" (the {}) is \"{}\", but the "
                          "loader's is \"{}\"\n  hint: the file was saved by "
                          "another agent or configuration than the one "
                          "loading it",
                          key, what, it->second, value));
}

}  // namespace navlab::safetensors
