// Tests of navlab/safetensors.h: round trips, the exact bytes of a small file
// (so the format cannot drift), every kind of corrupt file refused with a
// message naming the file (exit code 2), the data checksum, the loaders'
// checks, atomic writes, and a cross-check with the Python reader in
// scripts/safetensors_torch.py.
#include "navlab/safetensors.h"

#include <fmt/format.h>
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <optional>
#include <sstream>

#include "navlab/error.h"
#include "testing/cli_testing.h"

namespace navlab::safetensors {
namespace {

namespace fs = std::filesystem;
using namespace std::string_view_literals;
using ::testing::AllOf;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

using test_support::ReadFile;

void WriteBytes(const fs::path& p, std::string_view bytes) {
  std::ofstream(p, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// The little-endian bytes of `values`.
std::string FloatBytes(std::initializer_list<float> values) {
  std::string out;
  for (const float v : values) {
    const auto bits = std::bit_cast<uint32_t>(v);
    for (int k = 0; k < 4; ++k) out += static_cast<char>(bits >> (8 * k));
  }
  return out;
}

// A file with header `json` (unpadded) and data section `data`; the header
// length field is `length` if given.
std::string MakeFile(std::string_view json, std::string_view data = "",
                     std::optional<uint64_t> length = std::nullopt) {
  const uint64_t n = length.value_or(json.size());
  std::string out(8, '\0');
  std::memcpy(out.data(), &n, 8);
  return out.append(json).append(data);
}

// 0.25 * i - shift for i = 0..n-1: exact in float, easy to recompute in numpy.
std::vector<float> Ramp(size_t n, float shift) {
  std::vector<float> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = 0.25f * static_cast<float>(i) - shift;
  return v;
}

template <typename T>
std::vector<T> ToVector(std::span<const T> s) {
  return std::vector<T>(s.begin(), s.end());
}

bool SameBits(std::span<const float> a, std::span<const float> b) {
  return a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size_bytes()) == 0);
}

class SafetensorsTest : public ::testing::Test {
 protected:
  void SetUp() override {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    dir_ = fs::temp_directory_path() /
           fmt::format("navlab_safetensors_test_{}", getpid()) /
           fmt::format("{}.{}", info->test_suite_name(), info->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_.parent_path()); }

  // Writes `bytes` to `name` in the test's folder and returns the path.
  fs::path Put(const std::string& name, std::string_view bytes) {
    const fs::path p = dir_ / name;
    WriteBytes(p, bytes);
    return p;
  }

  // The message of the Error that reading `bytes` as a file throws; checks
  // that it starts with the file's path.
  std::string ReadError(std::string_view bytes) {
    const fs::path p = Put("bad.safetensors", bytes);
    try {
      File::Read(p);
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_THAT(what, ::testing::StartsWith(p.string() + ": "));
      return what;
    }
    ADD_FAILURE() << "reading did not fail";
    return "";
  }

  // The files in the test's folder.
  std::vector<std::string> Listing() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(dir_)) {
      names.push_back(e.path().filename().string());
    }
    std::sort(names.begin(), names.end());
    return names;
  }

  fs::path dir_;
};

TEST_F(SafetensorsTest, RoundTripKeepsOrderShapesBitsAndMetadata) {
  const std::vector<float> w = Ramp(12, 1.0f);     // [3, 4]
  const std::vector<float> b = Ramp(4, -2.0f);     // [4]
  const std::vector<float> cube = Ramp(24, 3.0f);  // [2, 3, 4]
  const std::vector<float> scalar = {42.5f};       // []
  const std::vector<float> special = {std::numeric_limits<float>::quiet_NaN(),
                                      std::numeric_limits<float>::infinity(),
                                      -std::numeric_limits<float>::infinity(),
                                      -0.0f,
                                      std::numeric_limits<float>::denorm_min(),
                                      std::numeric_limits<float>::max()};
  const std::vector<TensorView> tensors = {
      {"layer.1/weight", {3, 4}, w},
      {"bias", {4}, b},
      {"cube", {2, 3, 4}, cube},
      {"scalar", {}, scalar},
      {"empty", {0, 5}, {}},
      {"q\"uo\\te \xc3\xb1 \xf0\x9f\x90\xad", {6}, special},
      {"after_empty", {1}, scalar},
  };
  const std::map<std::string, std::string> metadata = {
      {"quote", "say \"hi\""},
      {"backslash", "C:\\runs\\"},
      {"unicode",
       "Morris \xf0\x9f\x90\xad maze, \xe6\x97\xa5\xe6\x9c\xac, "
       "caf\xc3\xa9"},
      {"control", "line 1\nline 2\ttab\x01\x1f\r\b\f"},
      {"", "empty key"},
      {"empty value", ""},
  };
  const fs::path p = dir_ / "model.safetensors";
  Write(p, tensors, metadata);

  const File f = File::Read(p);
  EXPECT_EQ(f.path(), p);
  std::map<std::string, std::string> read_back = f.metadata();
  EXPECT_EQ(read_back.erase(kChecksumKey), 1u);
  EXPECT_EQ(read_back, metadata);
  std::vector<std::string> names;
  for (const TensorView& t : tensors) names.push_back(t.name);
  EXPECT_EQ(f.Names(), names);  // the order given, not sorted
  for (const TensorView& t : tensors) {
    SCOPED_TRACE(t.name);
    ASSERT_TRUE(f.Contains(t.name));
    EXPECT_TRUE(std::ranges::equal(f.Shape(t.name), t.shape));
    EXPECT_TRUE(SameBits(f.Data(t.name), t.data));
  }
  EXPECT_FALSE(f.Contains("weight"));
}

TEST_F(SafetensorsTest, TinyFileHasExactlyTheseBytes) {
  const std::vector<float> a = {1.0f, -2.0f};
  const std::vector<float> s = {0.5f};
  const std::vector<TensorView> tensors = {{"a", {2}, a}, {"s", {}, s}};
  const fs::path p = dir_ / "tiny.safetensors";
  Write(p, tensors, {{"key", "v\"\\"}});

  // 173 bytes of JSON + 3 spaces = 176 = 0xb0; then 1.0f, -2.0f, 0.5f. The
  // checksum is Python's zlib.crc32(bytes.fromhex("0000803f000000c00000003f")).
  const std::string_view expected =
      "\xb0\0\0\0\0\0\0\0"
      R"({"__metadata__":{"key":"v\"\\","navlab.checksum":"crc32:332b058b"},)"
      R"("a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
      R"("s":{"dtype":"F32","shape":[],"data_offsets":[8,12]}})"
      "   "
      "\x00\x00\x80\x3f\x00\x00\x00\xc0"
      "\x00\x00\x00\x3f"sv;
  EXPECT_EQ(ReadFile(p), expected);
}

TEST_F(SafetensorsTest, NoTensorsAndNoMetadataIsTheChecksumAlone) {
  const fs::path p = dir_ / "empty.safetensors";
  Write(p, {});
  EXPECT_EQ(ReadFile(p),
            "\x38\0\0\0\0\0\0\0"
            R"({"__metadata__":{"navlab.checksum":"crc32:00000000"}}   )"sv);
  const File f = File::Read(p);
  EXPECT_TRUE(f.Names().empty());
  EXPECT_EQ(f.metadata().size(), 1u);
  // a file without any metadata (another writer) is read as well
  const File bare = File::Read(Put("bare.safetensors", MakeFile("{}")));
  EXPECT_TRUE(bare.metadata().empty());
}

TEST_F(SafetensorsTest, DataStartsEightByteAlignedAfterSpacePadding) {
  const std::vector<float> v = {1.0f, 2.0f};
  for (size_t len = 1; len <= 17; ++len) {
    SCOPED_TRACE(len);
    const std::vector<TensorView> tensors = {{std::string(len, 'x'), {2}, v}};
    const fs::path p = dir_ / "aligned.safetensors";
    Write(p, tensors);
    const std::string bytes = ReadFile(p);
    uint64_t n = 0;
    std::memcpy(&n, bytes.data(), 8);
    EXPECT_EQ((8 + n) % 8, 0u);
    ASSERT_EQ(bytes.size(), 8 + n + 8);
    const std::string header = bytes.substr(8, n);
    const size_t close = header.rfind('}');
    EXPECT_EQ(header.find_first_not_of(' ', close + 1), std::string::npos);
    EXPECT_LT(n - close - 1, 8u);  // no more padding than needed
    EXPECT_EQ(bytes.substr(8 + n), FloatBytes({1.0f, 2.0f}));
    EXPECT_TRUE(SameBits(File::Read(p).Data(std::string(len, 'x')), v));
  }
}

TEST_F(SafetensorsTest, ReadsAnyValidHeader) {
  // Whitespace everywhere, metadata last, escapes (\u with a surrogate pair,
  // \/), keys out of data order, unknown fields of any JSON type, an
  // unaligned data start.
  const std::string json = R"( {
    "second" : { "shape" : [ 1 ], "dtype" : "F32",
                 "data_offsets" : [ 8 , 12 ], "extra": [true, false, null,
                 -1.5e3, 0, -0, {"nested": [[]]}, "\u00e9"] },
    "first\/\u00e9\ud83d\udc2d\t" : {"dtype":"F32","shape":[2],
                                    "data_offsets":[0,8]},
    "__metadata__" : { "format" : "pt", "esc" : "\"\\\/\b\f\n\r\t\u0001" }
  }
)";
  const fs::path p =
      Put("any.safetensors", MakeFile(json, FloatBytes({1.0f, 2.0f, 3.0f})));
  const File f = File::Read(p);
  const std::string first = "first/\xc3\xa9\xf0\x9f\x90\xad\t";
  EXPECT_THAT(f.Names(), ElementsAre(first, "second"));
  EXPECT_THAT(ToVector(f.Data(first)), ElementsAre(1.0f, 2.0f));
  EXPECT_THAT(ToVector(f.Data("second")), ElementsAre(3.0f));
  EXPECT_THAT(ToVector(f.Shape("second")), ElementsAre(1));
  EXPECT_EQ(f.metadata().at("format"), "pt");
  EXPECT_EQ(f.metadata().at("esc"), "\"\\/\b\f\n\r\t\x01");
}

TEST_F(SafetensorsTest, CopyToCopiesWhenTheShapeMatches) {
  const std::vector<float> w = Ramp(6, 0.0f);
  const std::vector<TensorView> tensors = {{"w", {2, 3}, w}};
  const fs::path p = dir_ / "m.safetensors";
  Write(p, tensors);
  const File f = File::Read(p);
  std::vector<float> out(6, -1.0f);
  const std::vector<int64_t> shape = {2, 3};
  f.CopyTo("w", shape, out);
  EXPECT_EQ(out, w);
}

TEST_F(SafetensorsTest, CopyToShapeMismatchNamesFileTensorAndBothShapes) {
  const std::vector<float> w = Ramp(6, 0.0f);
  const std::vector<TensorView> tensors = {{"q.weight", {2, 3}, w}};
  const fs::path p = dir_ / "m.safetensors";
  Write(p, tensors);
  const File f = File::Read(p);
  std::vector<float> out(6, -1.0f);
  const std::vector<int64_t> transposed = {3, 2};
  try {
    f.CopyTo("q.weight", transposed, out);
    FAIL() << "CopyTo should have thrown";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr(p.string()), HasSubstr("q.weight"),
                                HasSubstr("[2, 3]"), HasSubstr("[3, 2]")));
  }
  // The right shape but too small a destination.
  std::vector<float> small(5);
  const std::vector<int64_t> shape = {2, 3};
  EXPECT_THROW(f.CopyTo("q.weight", shape, small), Error);
  EXPECT_EQ(out, std::vector<float>(6, -1.0f));  // untouched
}

TEST_F(SafetensorsTest, MissingTensorNamesFileTensorAndWhatThereIs) {
  const std::vector<float> v = {1.0f};
  const std::vector<TensorView> tensors = {{"alpha", {1}, v}, {"beta", {1}, v}};
  const fs::path p = dir_ / "m.safetensors";
  Write(p, tensors);
  const File f = File::Read(p);
  const auto message = [](auto call) -> std::string {
    try {
      call();
    } catch (const Error& e) {
      return e.what();
    }
    return "no error";
  };
  const auto expected = AllOf(HasSubstr(p.string()), HasSubstr("\"gamma\""),
                              HasSubstr("\"alpha\", \"beta\""));
  EXPECT_THAT(message([&] { f.Data("gamma"); }), expected);
  EXPECT_THAT(message([&] { f.Shape("gamma"); }), expected);
  std::vector<float> out(1);
  const std::vector<int64_t> shape = {1};
  EXPECT_THAT(message([&] { f.CopyTo("gamma", shape, out); }), expected);
}

TEST_F(SafetensorsTest, MissingFileIsAnError) {
  try {
    File::Read(dir_ / "nope.safetensors");
    FAIL() << "reading should have failed";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("nope.safetensors"),
                                HasSubstr("No such file")));
  }
  EXPECT_THROW(File::Read(dir_), Error);  // a directory
}

TEST_F(SafetensorsTest, TruncatedFileIsAnError) {
  const std::vector<float> v = Ramp(6, 0.0f);
  const std::vector<TensorView> tensors = {{"w", {6}, v}};
  const fs::path p = dir_ / "m.safetensors";
  Write(p, tensors);
  const std::string bytes = ReadFile(p);
  EXPECT_THAT(ReadError(bytes.substr(0, bytes.size() - 4)),
              AllOf(HasSubstr("\"w\""), HasSubstr("truncated")));
  EXPECT_THAT(ReadError(bytes.substr(0, 20)),
              HasSubstr("header length"));  // inside the header
  EXPECT_THAT(ReadError(bytes.substr(0, 5)), HasSubstr("5 bytes"));
  EXPECT_THAT(ReadError(""), HasSubstr("0 bytes"));
}

TEST_F(SafetensorsTest, BadHeaderLengthIsAnError) {
  const std::string json = "{}";
  EXPECT_THAT(ReadError(MakeFile(json, "", 3)), HasSubstr("header length 3"));
  EXPECT_THAT(ReadError(MakeFile(json, "", uint64_t{1} << 63)),
              HasSubstr("header length 9223372036854775808"));
  EXPECT_THAT(ReadError(MakeFile(json, "", 0)),
              HasSubstr("malformed JSON header"));
  // A length that stops short of the end of the JSON.
  EXPECT_THAT(ReadError(MakeFile(json, "", 1)),
              HasSubstr("malformed JSON header"));
}

TEST_F(SafetensorsTest, MalformedJsonIsAnError) {
  const std::string deep = std::string(100, '[') + std::string(100, ']');
  for (const std::string_view json : {
           "{"sv,
           "{\"a\":"sv,
           "{\"a\" 1}"sv,
           "{\"a\":1,}"sv,
           "{,}"sv,
           "{\"a\":[1 2]}"sv,
           "{'a':1}"sv,
           "{\"a\":tru}"sv,
           "{\"a\":01}"sv,
           "{\"a\":1.}"sv,
           "{\"a\":-}"sv,
           "{\"a\":1e}"sv,
           "{\"unterminated}"sv,
           "{\"bad escape \\q\":1}"sv,
           "{\"bad hex \\u12g4\":1}"sv,
           "{\"lone low \\udc00\":1}"sv,
           "{\"lone high \\ud83d\":1}"sv,
           "{\"high then no low \\ud83d\\u0041\":1}"sv,
           "{\"raw\ncontrol\":1}"sv,
           "{\"bad utf8 \xff\":1}"sv,
           "{\"overlong \xc0\xaf\":1}"sv,
           "{\"surrogate \xed\xa0\x80\":1}"sv,
           "{\"cut \xe6\x97\":1}"sv,
           "{\"a\":1,\"a\":2}"sv,
           "{} x"sv,
           "{}\0"sv,
           "{}}"sv,
           ""sv,
           "   "sv,
           std::string_view(deep),
       }) {
    SCOPED_TRACE(json);
    EXPECT_THAT(ReadError(MakeFile(json)), HasSubstr("malformed JSON header"));
  }
  // The message points at the offending byte's file offset: 8 + 5.
  EXPECT_THAT(ReadError(MakeFile("{\"a\" 1}")), HasSubstr("file offset 13"));
  EXPECT_THAT(ReadError(MakeFile("{\"a\":1,\"a\":2}")),
              HasSubstr("duplicate key \"a\""));
}

TEST_F(SafetensorsTest, HeaderThatIsNotAnObjectIsAnError) {
  EXPECT_THAT(ReadError(MakeFile("[]")), HasSubstr("not an object"));
  EXPECT_THAT(ReadError(MakeFile("\"x\"")), HasSubstr("not an object"));
}

TEST_F(SafetensorsTest, OffsetsOutOfRangeAreAnError) {
  const std::string json =
      R"({"w":{"dtype":"F32","shape":[2],"data_offsets":[4,12]}})";
  EXPECT_THAT(ReadError(MakeFile(json, FloatBytes({1, 2}))),
              AllOf(HasSubstr("\"w\""), HasSubstr("[4, 12]"),
                    HasSubstr("8-byte data section")));
  const std::string huge =
      R"({"w":{"dtype":"F32","shape":[0],)"
      R"("data_offsets":[9223372036854775807,9223372036854775807]}})";
  EXPECT_THAT(ReadError(MakeFile(huge)), HasSubstr("beyond"));
}

TEST_F(SafetensorsTest, SizeThatDoesNotMatchTheShapeIsAnError) {
  const std::string json =
      R"({"w":{"dtype":"F32","shape":[2,2],"data_offsets":[0,12]}})";
  EXPECT_THAT(ReadError(MakeFile(json, FloatBytes({1, 2, 3}))),
              AllOf(HasSubstr("\"w\""), HasSubstr("12 bytes"),
                    HasSubstr("[2, 2]"), HasSubstr("needs 16")));
  const std::string overflow =
      R"({"w":{"dtype":"F32","shape":[4294967296,4294967296],)"
      R"("data_offsets":[0,0]}})";
  EXPECT_THAT(ReadError(MakeFile(overflow)), HasSubstr("too large"));
}

TEST_F(SafetensorsTest, OverlapsGapsAndUncoveredBytesAreAnError) {
  const std::string data = FloatBytes({1, 2, 3, 4});
  EXPECT_THAT(
      ReadError(
          MakeFile(R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,12]},)"
                   R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})",
                   data)),
      AllOf(HasSubstr("\"a\""), HasSubstr("\"b\""), HasSubstr("overlap")));
  EXPECT_THAT(ReadError(MakeFile(
                  R"({"a":{"dtype":"F32","shape":[1],"data_offsets":[0,4]},)"
                  R"("b":{"dtype":"F32","shape":[2],"data_offsets":[8,16]}})",
                  data)),
              HasSubstr("bytes 4..8 of the data section belong to no tensor"));
  EXPECT_THAT(
      ReadError(MakeFile(
          R"({"a":{"dtype":"F32","shape":[3],"data_offsets":[0,12]}})", data)),
      HasSubstr("bytes 12..16 of the data section belong to no tensor"));
}

TEST_F(SafetensorsTest, DtypeOtherThanF32IsRefusedByName) {
  for (const std::string dtype : {"BF16", "F16", "F64", "I64", "U8", "BOOL"}) {
    const std::string json = fmt::format(
        R"({{"w":{{"dtype":"{}","shape":[2],"data_offsets":[0,8]}}}})", dtype);
    EXPECT_THAT(ReadError(MakeFile(json, FloatBytes({1, 2}))),
                AllOf(HasSubstr("\"w\""), HasSubstr("\"" + dtype + "\"")));
  }
}

TEST_F(SafetensorsTest, BadEntryFieldsAreAnError) {
  const std::string data = FloatBytes({1, 2});
  const auto error = [&](std::string_view entry) {
    return ReadError(MakeFile(fmt::format(R"({{"w":{}}})", entry), data));
  };
  EXPECT_THAT(error("[]"), HasSubstr("expected an object, found an array"));
  EXPECT_THAT(error(R"({"shape":[2],"data_offsets":[0,8]})"),
              HasSubstr("missing \"dtype\""));
  EXPECT_THAT(error(R"({"dtype":"F32","data_offsets":[0,8]})"),
              HasSubstr("missing \"shape\""));
  EXPECT_THAT(error(R"({"dtype":"F32","shape":[2]})"),
              HasSubstr("missing \"data_offsets\""));
  EXPECT_THAT(error(R"({"dtype":32,"shape":[2],"data_offsets":[0,8]})"),
              HasSubstr("\"dtype\" must be a string"));
  for (const std::string_view shape : {"[-2]", "[2.0]", "[\"2\"]", "2", "[[2]]",
                                       "[1e1]", "[99999999999999999999]"}) {
    EXPECT_THAT(
        error(fmt::format(
            R"({{"dtype":"F32","shape":{},"data_offsets":[0,8]}})", shape)),
        HasSubstr("\"shape\" must be an array"))
        << shape;
  }
  for (const std::string_view offsets :
       {"[0]", "[0,4,8]", "[-4,4]", "[0,8.0]", "{}", "[0,null]"}) {
    EXPECT_THAT(
        error(fmt::format(R"({{"dtype":"F32","shape":[2],"data_offsets":{}}})",
                          offsets)),
        HasSubstr("\"data_offsets\" must be [begin, end]"))
        << offsets;
  }
  EXPECT_THAT(error(R"({"dtype":"F32","shape":[2],"data_offsets":[8,0]})"),
              HasSubstr("end before they begin"));
  EXPECT_THAT(
      ReadError(MakeFile(R"({"__metadata__":{"step":1000}})")),
      AllOf(HasSubstr("must map strings to strings"), HasSubstr("\"step\"")));
  EXPECT_THAT(ReadError(MakeFile(R"({"__metadata__":["a"]})")),
              HasSubstr("\"__metadata__\" must be an object"));
}

TEST_F(SafetensorsTest, WriteRejectsBadTensorsNamingFileAndTensor) {
  const std::vector<float> v = {1.0f, 2.0f};
  const fs::path p = dir_ / "m.safetensors";
  const auto error = [&](std::vector<TensorView> tensors,
                         std::map<std::string, std::string> metadata = {}) {
    try {
      Write(p, tensors, metadata);
    } catch (const Error& e) {
      const std::string what = e.what();
      EXPECT_THAT(what, ::testing::StartsWith(p.string() + ": "));
      return what;
    }
    ADD_FAILURE() << "Write did not fail";
    return std::string();
  };
  EXPECT_THAT(error({{"w", {2}, v}, {"b", {2}, v}, {"w", {2}, v}}),
              HasSubstr("two tensors are named \"w\""));
  EXPECT_THAT(error({{"w", {2}, v}, {"", {2}, v}}),
              HasSubstr("tensor #1 has an empty name"));
  EXPECT_THAT(error({{"__metadata__", {2}, v}}), HasSubstr("__metadata__"));
  EXPECT_THAT(error({{"w", {3}, v}}),
              AllOf(HasSubstr("\"w\""), HasSubstr("[3] has 3 values"),
                    HasSubstr("2 were given")));
  EXPECT_THAT(error({{"w", {1, 2, 3}, v}}), HasSubstr("[1, 2, 3]"));
  EXPECT_THAT(error({{"w", {}, v}}), HasSubstr("shape [] has 1 values"));
  EXPECT_THAT(error({{"w", {-1, -2}, v}}),
              AllOf(HasSubstr("\"w\""), HasSubstr("negative dimension")));
  EXPECT_THAT(error({{"w", {int64_t{1} << 62, 8}, v}}), HasSubstr("too many"));
  EXPECT_THAT(error({{"bad \xff", {2}, v}}), HasSubstr("not valid UTF-8"));
  EXPECT_THAT(error({{"w", {2}, v}}, {{"k", "bad \xc3"}}),
              AllOf(HasSubstr("\"k\""), HasSubstr("not valid UTF-8")));
  EXPECT_THAT(error({{"w", {2}, v}}, {{"\xc3", "v"}}),
              HasSubstr("not valid UTF-8"));
  EXPECT_TRUE(Listing().empty()) << "no file, not even a temporary one";
}

TEST_F(SafetensorsTest, ReadErrorsAreBadInputExitCodeTwo) {
  try {
    File::Read(Put("bad.safetensors", "abc"));
    FAIL() << "reading should have failed";
  } catch (const UsageError& e) {
    EXPECT_EQ(e.ExitCode(), 2);
  }
  EXPECT_THROW(File::Read(Put("json.safetensors", MakeFile("{"))), UsageError);
  EXPECT_THROW(File::Read(dir_ / "nope.safetensors"), UsageError);
}

TEST_F(SafetensorsTest, TheChecksumCoversEveryDataByte) {
  const std::vector<float> w = Ramp(12, 1.0f);
  const std::vector<float> b = Ramp(3, 0.5f);
  const std::vector<TensorView> tensors = {{"w", {3, 4}, w}, {"b", {3}, b}};
  const fs::path p = dir_ / "m.safetensors";
  // a value given for the key is replaced by the real checksum
  Write(p, tensors, {{kChecksumKey, "crc32:00000000"}, {"note", "x"}});
  const std::string bytes = ReadFile(p);
  const File f = File::Read(p);
  EXPECT_THAT(f.metadata().at(kChecksumKey),
              ::testing::MatchesRegex("crc32:[0-9a-f]{8}"));
  EXPECT_NE(f.metadata().at(kChecksumKey), "crc32:00000000");
  const size_t data_start = bytes.size() - (w.size() + b.size()) * 4;
  for (const size_t at : {data_start, data_start + 17, bytes.size() - 1}) {
    SCOPED_TRACE(at);
    std::string flipped = bytes;
    flipped[at] = static_cast<char>(flipped[at] ^ 0x01);
    EXPECT_THAT(
        ReadError(flipped),
        AllOf(HasSubstr("the data does not match its checksum"),
              HasSubstr(f.metadata().at(kChecksumKey)), HasSubstr("damaged")));
  }
  // a checksum that is no CRC-32 is refused, not skipped
  const std::string recorded = f.metadata().at(kChecksumKey);
  std::string other = bytes;
  other.replace(other.find(recorded), recorded.size(),
                "md5:0123456789");  // same length
  EXPECT_THAT(ReadError(other), HasSubstr("not \"crc32:\" and 8 hex digits"));
}

TEST_F(SafetensorsTest, FilesThatAreNotRegularAreRefusedWithoutBlocking) {
  // Opening a FIFO that no one writes blocks forever: it must not be opened.
  const fs::path fifo = dir_ / "fifo.safetensors";
  ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
  const auto message = [](const fs::path& p) {
    try {
      File::Read(p);
    } catch (const UsageError& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(message(fifo),
              AllOf(::testing::StartsWith(fifo.string() + ": "),
                    HasSubstr("a FIFO (named pipe), not a regular file")));
  fs::create_directories(dir_ / "folder.safetensors");
  EXPECT_THAT(message(dir_ / "folder.safetensors"), HasSubstr("a folder"));
  EXPECT_THAT(message("/dev/null"), HasSubstr("a character device"));
  // through a symlink too
  fs::create_symlink(fifo, dir_ / "link.safetensors");
  EXPECT_THAT(message(dir_ / "link.safetensors"), HasSubstr("FIFO"));
}

TEST_F(SafetensorsTest, LoaderChecksNameWhatDiffers) {
  const std::vector<float> w = {1.0f, 2.0f, 3.0f, 4.0f};
  const std::vector<float> bad = {0.0f, std::numeric_limits<float>::quiet_NaN(),
                                  std::numeric_limits<float>::infinity(), 1.0f};
  const std::vector<TensorView> tensors = {
      {"w", {2, 2}, w}, {"b", {4}, bad}, {"extra", {4}, w}};
  const fs::path p = dir_ / "m.safetensors";
  Write(p, tensors, {{"navlab.obs_dim", "24"}});
  const File f = File::Read(p);
  const auto message = [](const std::function<void()>& check) {
    try {
      check();
    } catch (const UsageError& e) {
      return std::string(e.what());
    }
    return std::string("passed");
  };
  const std::vector<std::string> names = {"w", "b", "gone", "also_gone"};
  EXPECT_THAT(message([&] { f.ExpectNames(names); }),
              AllOf(::testing::StartsWith(p.string() + ": "),
                    HasSubstr("2 missing tensor(s): \"gone\", \"also_gone\""),
                    HasSubstr("1 unexpected tensor(s): \"extra\"")));
  const std::vector<std::string> exact = {"extra", "w", "b"};
  EXPECT_EQ(message([&] { f.ExpectNames(exact); }), "passed");
  const std::vector<int64_t> shape = {4}, wrong = {4, 1};
  EXPECT_EQ(message([&] { f.ExpectShape("b", shape); }), "passed");
  EXPECT_THAT(message([&] { f.ExpectShape("b", wrong); }),
              HasSubstr("tensor \"b\" has shape [4], expected [4, 1]"));
  EXPECT_EQ(message([&] { f.ExpectFinite("w"); }), "passed");
  EXPECT_THAT(message([&] { f.ExpectFinite("b"); }),
              HasSubstr("tensor \"b\" holds nan at index 1 (2 of its 4 values "
                        "are not finite)"));
  EXPECT_EQ(message([&] { f.ExpectMetadata("navlab.obs_dim", "24", "size"); }),
            "passed");
  EXPECT_THAT(
      message([&] { f.ExpectMetadata("navlab.obs_dim", "12", "size"); }),
      HasSubstr("metadata \"navlab.obs_dim\" (the size) is \"24\", but "
                "the loader's is \"12\""));
  // a key the file does not record passes: older files are still read
  EXPECT_EQ(
      message([&] { f.ExpectMetadata("navlab.plugin", "dtqn", "plugin"); }),
      "passed");
}

TEST_F(SafetensorsTest, WriteLeavesNoTemporaryFile) {
  const std::vector<float> v = Ramp(1000, 0.0f);
  const std::vector<TensorView> tensors = {{"w", {10, 100}, v}};
  Write(dir_ / "model.safetensors", tensors);
  Write(dir_ / "model.safetensors", tensors);  // replacing an existing file
  EXPECT_THAT(Listing(), ElementsAre("model.safetensors"));
}

TEST_F(SafetensorsTest, FailedWriteKeepsTheExistingFile) {
  const std::vector<float> v = {1.0f, 2.0f};
  const fs::path p = dir_ / "model.safetensors";
  const std::vector<TensorView> good = {{"w", {2}, v}};
  Write(p, good, {{"version", "1"}});
  const std::string before = ReadFile(p);
  const std::vector<TensorView> bad = {{"w", {2}, v}, {"w", {2}, v}};
  EXPECT_THROW(Write(p, bad), Error);
  EXPECT_EQ(ReadFile(p), before);
  EXPECT_THAT(Listing(), ElementsAre("model.safetensors"));
}

TEST_F(SafetensorsTest, IoErrorsNameTheFileAndLeaveNothingBehind) {
  const std::vector<float> v = {1.0f, 2.0f};
  const std::vector<TensorView> tensors = {{"w", {2}, v}};
  // The destination is a non-empty folder: the final rename fails.
  const fs::path folder = dir_ / "model.safetensors";
  fs::create_directories(folder / "keep");
  try {
    Write(folder, tensors);
    FAIL() << "Write should have failed";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), ::testing::StartsWith(folder.string() + ": "));
  }
  EXPECT_TRUE(fs::is_directory(folder / "keep"));
  EXPECT_THAT(Listing(), ElementsAre("model.safetensors"));
  // No such folder.
  const fs::path missing = dir_ / "no" / "such" / "model.safetensors";
  try {
    Write(missing, tensors);
    FAIL() << "Write should have failed";
  } catch (const Error& e) {
    EXPECT_THAT(e.what(), ::testing::StartsWith(missing.string() + ": "));
  }
}

// The cross-check: numpy, through scripts/safetensors_torch.py, reads what
// navlab writes. NAVLAB_PYTHON is defined when CMake found a Python with
// numpy (tests/CMakeLists.txt).
constexpr std::string_view kPythonCheck = R"PY(
import subprocess, sys, zlib
script, path = sys.argv[1], sys.argv[2]
sys.path.insert(0, script.rsplit("/", 1)[0])
import numpy as np
import safetensors_torch as st

def ramp(shape, shift):
    n = int(np.prod(shape, dtype=np.int64))
    ramp = np.arange(n, dtype=np.float64) * 0.25 - shift
    return ramp.astype(np.float32).reshape(shape)

expected = {
    "w": ramp((2, 3), 1.0),
    "bias": ramp((3,), -2.0),
    "cube": ramp((2, 3, 4), 3.0),
    "scalar": np.array(42.5, dtype=np.float32),
    "empty": np.zeros((0, 4), dtype=np.float32),
    "caf\u00e9 \U0001f42d": ramp((5,), 0.0),
}
arrays = st.load(path)
assert list(arrays) == list(expected) + ["special"], list(arrays)
for name, want in expected.items():
    got = arrays[name]
    assert got.dtype == np.float32, (name, got.dtype)
    assert got.shape == want.shape, (name, got.shape, want.shape)
    assert np.array_equal(got, want), (name, got, want)
    assert got.flags.writeable and got.flags.c_contiguous, name
special = st.load(path)["special"].view(np.uint32)
assert list(special) == [0x7FC00000, 0x7F800000, 0xFF800000, 0x80000000, 1], \
    special

meta = st.load_metadata(path)
checksum = meta.pop("navlab.checksum")
assert meta == {"quote": 'say "hi"', "backslash": "C:\\runs\\",
                "unicode": "\U0001f42d \u65e5\u672c", "newline": "a\nb"}, meta
with open(path, "rb") as f:
    data = f.read()
header_end = 8 + int.from_bytes(data[:8], "little")
assert checksum == "crc32:%08x" % zlib.crc32(data[header_end:]), checksum

# The command line lists every tensor with its dtype and shape.
out = subprocess.run([sys.executable, script, path], capture_output=True,
                     text=True, check=True).stdout
for line in ["w  F32  [2, 3]", "cube  F32  [2, 3, 4]", "scalar  F32  []"]:
    assert any(l.split() == line.split() for l in out.splitlines()), (line, out)

# A truncated copy is refused, and so is one whose data changed.
with open(path + ".flip", "wb") as f:
    f.write(data[:-1] + bytes([data[-1] ^ 1]))
try:
    st.load(path + ".flip")
    raise AssertionError("a damaged file was accepted")
except st.SafetensorsError as e:
    assert "checksum" in str(e), e
with open(path + ".cut", "wb") as f:
    f.write(data[:-4])
try:
    st.load(path + ".cut")
    raise AssertionError("a truncated file was accepted")
except st.SafetensorsError as e:
    assert "truncated" in str(e), e
print("ok")
)PY";

TEST_F(SafetensorsTest, PythonNumpyReadsWhatNavlabWrites) {
#ifndef NAVLAB_PYTHON
  GTEST_SKIP() << "no Python with numpy when CMake ran "
                  "(apt-get install python3-numpy, then reconfigure)";
#else
  const std::vector<float> w = Ramp(6, 1.0f);
  const std::vector<float> bias = Ramp(3, -2.0f);
  const std::vector<float> cube = Ramp(24, 3.0f);
  const std::vector<float> scalar = {42.5f};
  const std::vector<float> unicode = Ramp(5, 0.0f);
  const std::vector<float> special = {std::numeric_limits<float>::quiet_NaN(),
                                      std::numeric_limits<float>::infinity(),
                                      -std::numeric_limits<float>::infinity(),
                                      -0.0f,
                                      std::numeric_limits<float>::denorm_min()};
  const std::vector<TensorView> tensors = {
      {"w", {2, 3}, w},          {"bias", {3}, bias},
      {"cube", {2, 3, 4}, cube}, {"scalar", {}, scalar},
      {"empty", {0, 4}, {}},     {"caf\xc3\xa9 \xf0\x9f\x90\xad", {5}, unicode},
      {"special", {5}, special},
  };
  const fs::path model = dir_ / "model.safetensors";
  Write(model, tensors,
        {{"quote", "say \"hi\""},
         {"backslash", "C:\\runs\\"},
         {"unicode", "\xf0\x9f\x90\xad \xe6\x97\xa5\xe6\x9c\xac"},
         {"newline", "a\nb"}});
  const fs::path check = Put("check.py", kPythonCheck);
  const fs::path log = dir_ / "python.log";
  const std::string command = fmt::format(
      "'{}' '{}' '{}/scripts/safetensors_torch.py' '{}' > '{}' 2>&1",
      NAVLAB_PYTHON, check.string(), NAVLAB_SOURCE_DIR, model.string(),
      log.string());
  const int status = std::system(command.c_str());
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << command << "\n"
                                                             << ReadFile(log);
  EXPECT_EQ(ReadFile(log), "ok\n");
#endif
}

}  // namespace
}  // namespace navlab::safetensors
