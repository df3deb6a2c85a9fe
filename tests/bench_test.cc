// `navlab bench` end to end, with a tiny budget: every phase runs through the
// plugin interface, the options select and reject as documented, and the JSON
// parses with the keys scripts/bench_vs_torch.sh reads. Speed is measured,
// never asserted: the only numbers checked are the FLOP counts, which must
// equal those of the PyTorch peer (../shared/bench/dtqn_torch.py).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "cli.h"
#include "registry.h"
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

// A small strict JSON reader, enough to check that the output parses.
struct Json {
  enum class Kind { kNull, kBool, kNumber, kString, kArray, kObject };
  Kind kind = Kind::kNull;
  bool boolean = false;
  double number = 0.0;
  std::string string;
  std::vector<Json> array;
  std::map<std::string, Json> object;

  bool Has(const std::string& key) const {
    return kind == Kind::kObject && object.count(key) > 0;
  }
  const Json& operator[](const std::string& key) const {
    return object.at(key);
  }
};

class JsonReader {
 public:
  explicit JsonReader(std::string_view text) : s_(text) {}

  Json Read() {
    Json v = Value();
    SkipSpace();
    if (i_ != s_.size()) Fail("trailing characters");
    return v;
  }

 private:
  [[noreturn]] void Fail(const std::string& what) const {
    throw std::runtime_error("JSON: " + what + " at offset " +
                             std::to_string(i_));
  }
  void SkipSpace() {
    while (i_ < s_.size() && std::isspace(static_cast<unsigned char>(s_[i_])))
      ++i_;
  }
  char Peek() {
    SkipSpace();
    if (i_ >= s_.size()) Fail("unexpected end");
    return s_[i_];
  }
  void Expect(char c) {
    if (Peek() != c) Fail(std::string("expected '") + c + "'");
    ++i_;
  }

  Json Value() {
    Json v;
    const char c = Peek();
    if (c == '{') {
      v.kind = Json::Kind::kObject;
      ++i_;
      if (Peek() == '}') {
        ++i_;
        return v;
      }
      while (true) {
        std::string key = String();
        Expect(':');
        if (v.object.count(key)) Fail("duplicate key " + key);
        v.object[key] = Value();
        if (Peek() == ',') {
          ++i_;
          continue;
        }
        Expect('}');
        return v;
      }
    }
    if (c == '[') {
      v.kind = Json::Kind::kArray;
      ++i_;
      if (Peek() == ']') {
        ++i_;
        return v;
      }
      while (true) {
        v.array.push_back(Value());
        if (Peek() == ',') {
          ++i_;
          continue;
        }
        Expect(']');
        return v;
      }
    }
    if (c == '"') {
      v.kind = Json::Kind::kString;
      v.string = String();
      return v;
    }
    for (const auto& [word, kind, value] :
         {std::tuple{"true", Json::Kind::kBool, true},
          std::tuple{"false", Json::Kind::kBool, false},
          std::tuple{"null", Json::Kind::kNull, false}}) {
      if (s_.substr(i_, std::string_view(word).size()) == word) {
        i_ += std::string_view(word).size();
        v.kind = kind;
        v.boolean = value;
        return v;
      }
    }
    const size_t start = i_;
    while (i_ < s_.size() && std::string_view("+-0123456789.eE").find(s_[i_]) !=
                                 std::string_view::npos) {
      ++i_;
    }
    const std::string number(s_.substr(start, i_ - start));
    size_t used = 0;
    try {
      v.number = std::stod(number, &used);
    } catch (const std::exception&) {
      used = 0;
    }
    if (number.empty() || used != number.size()) Fail("bad value");
    v.kind = Json::Kind::kNumber;
    return v;
  }

  std::string String() {
    Expect('"');
    std::string out;
    while (true) {
      if (i_ >= s_.size()) Fail("unterminated string");
      const char c = s_[i_++];
      if (c == '"') return out;
      if (static_cast<unsigned char>(c) < 0x20)
        Fail("control character in string");
      if (c != '\\') {
        out += c;
        continue;
      }
      if (i_ >= s_.size()) Fail("unterminated escape");
      const char e = s_[i_++];
      switch (e) {
        case '"':
        case '\\':
        case '/':
          out += e;
          break;
        case 'n':
          out += '\n';
          break;
        case 't':
          out += '\t';
          break;
        case 'r':
          out += '\r';
          break;
        case 'b':
          out += '\b';
          break;
        case 'f':
          out += '\f';
          break;
        case 'u': {
          if (i_ + 4 > s_.size()) Fail("short \\u escape");
          const int code =
              std::stoi(std::string(s_.substr(i_, 4)), nullptr, 16);
          i_ += 4;
          if (code >= 0x80) Fail("non-ASCII \\u escape (not needed here)");
          out += static_cast<char>(code);
          break;
        }
        default:
          Fail("bad escape");
      }
    }
  }

  std::string_view s_;
  size_t i_ = 0;
};

Json ReadJson(const fs::path& p) { return JsonReader(test_support::ReadFile(p)).Read(); }

bool Loaded(const std::string& agent) {
  const Registry registry = Registry::LoadDefault();
  const LoadedPlugin* p = registry.Find(agent);
  return p != nullptr && p->descriptor->kind == PluginKind::kAgent;
}

// The record of `phase` for `model` at length `length`, or null.
const Json* Record(const Json& doc, const std::string& phase,
                   const std::string& model, int length) {
  for (const Json& r : doc["results"].array) {
    if (r["phase"].string == phase && r.Has("model") &&
        r["model"].string == model && r["L"].number == length) {
      return &r;
    }
  }
  return nullptr;
}

class BenchTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ =
        fs::temp_directory_path() /
        ("navlab_bench_" +
         std::string(
             ::testing::UnitTest::GetInstance()->current_test_info()->name()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  fs::path dir_;
};

TEST_F(BenchTest, Help) {
  const Result r = Cli({"bench", "--help"});
  EXPECT_EQ(r.code, 0);
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("usage: navlab bench"), HasSubstr("--only"),
                    HasSubstr("--lengths"), HasSubstr("--json")));
}

// Every phase with a tiny budget; the JSON has what a comparison with the
// peer needs, and the FLOP counts are the peer's.
TEST_F(BenchTest, EveryPhaseRunsAndTheJsonHasThePeersKeys) {
  ASSERT_TRUE(Loaded("dtqn"))
      << "build the plugins first (ninja navlab_runtime)";
  const fs::path json = dir_ / "bench.json";
  const Result r =
      Cli({"bench", "--seconds", "0.01", "--lengths", "5", "--reps", "2",
           "--warmup", "1", "--json", json.string()});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("machine  "), HasSubstr("build    "),
                    HasSubstr("env circular_mwm"),
                    HasSubstr("env circular_mwm + sightlines_raw"),
                    HasSubstr("train dtqn B=64 L=5"), HasSubstr("act dtqn L=5"),
                    HasSubstr("median ms"), HasSubstr("GFLOP/s")));

  const Json doc = ReadJson(json);
  for (const char* key : {"machine", "build", "threads", "results"}) {
    EXPECT_TRUE(doc.Has(key)) << key;
  }
  EXPECT_FALSE(doc["machine"]["cpu"].string.empty());
  EXPECT_GE(doc["machine"]["cpus"].number, 1);
  for (const char* key : {"compiler", "build_type", "flags", "eigen"}) {
    EXPECT_EQ(doc["build"][key].kind, Json::Kind::kString) << key;
  }
  EXPECT_EQ(doc["threads"].number, 1);

  int env = 0, agent = 0, peak = 0;
  for (const Json& rec : doc["results"].array) {
    ASSERT_TRUE(rec.Has("name") && rec.Has("phase"));
    if (rec["phase"].string == "env") {
      ++env;
      for (const char* key : {"unit", "rate", "ns_per_op", "ops"}) {
        EXPECT_TRUE(rec.Has(key)) << key;
      }
      continue;
    }
    if (rec["phase"].string == "peak") {
      // the FMA throughput the GFLOP/s of the others are a fraction of
      EXPECT_GT(rec["gflops"].number, 1.0);
      EXPECT_GT(rec["flops"].number, 0.0);
      ++peak;
      continue;
    }
    ++agent;
    for (const char* key : {"plugin", "model", "B", "L", "median_ms", "min_ms",
                            "mean_ms", "reps", "flops", "gflops"}) {
      EXPECT_TRUE(rec.Has(key)) << rec["name"].string << ": " << key;
    }
    EXPECT_THAT(rec["phase"].string, ::testing::AnyOf("train", "act"));
    EXPECT_GT(rec["median_ms"].number, 0.0);
    EXPECT_LE(rec["min_ms"].number, rec["median_ms"].number);
  }
  EXPECT_GT(env, 0);
  EXPECT_GT(agent, 0);
  EXPECT_EQ(peak, 1);

  // the peer's train_flops(dtqn_fwd_macs(64, 5)) and 2 * dtqn_fwd_macs(1, 5)
  const Json* train = Record(doc, "train", "dtqn", 5);
  ASSERT_NE(train, nullptr);
  EXPECT_EQ((*train)["B"].number, 64);
  EXPECT_EQ((*train)["reps"].number, 2);
  EXPECT_EQ((*train)["flops"].number, 1022361600.0);
  const Json* act = Record(doc, "act", "dtqn", 5);
  ASSERT_NE(act, nullptr);
  EXPECT_EQ((*act)["B"].number, 1);
  EXPECT_EQ((*act)["reps"].number, 20);
  EXPECT_EQ((*act)["flops"].number, 3993600.0);

  if (Loaded("drqn")) {
    // train_flops(gru_fwd_macs(64, 5)); acting: one step, 2 * gru_fwd_macs(1,
    // 1)
    const Json* gru_train = Record(doc, "train", "gru", 5);
    ASSERT_NE(gru_train, nullptr);
    EXPECT_EQ((*gru_train)["plugin"].string, "drqn");
    EXPECT_EQ((*gru_train)["flops"].number, 260833280.0);
    const Json* gru_act = Record(doc, "act", "gru", 1);
    ASSERT_NE(gru_act, nullptr);
    EXPECT_EQ((*gru_act)["flops"].number, 203776.0);
    EXPECT_THAT(r.out, HasSubstr("act drqn carried"));
  }
}

TEST_F(BenchTest, JsonReplacesOnlyAFileItWrote) {
  const std::vector<std::string> quick = {"bench",    "--only",  "env",
                                          "--filter", "square_mwm",
                                          "--seconds", "0.01"};
  auto with_json = [&](const fs::path& json) {
    std::vector<std::string> args = quick;
    args.insert(args.end(), {"--json", json.string()});
    return Cli(args);
  };
  const fs::path mine = dir_ / "mine.json";
  std::ofstream(mine) << "{\"notes\": 1}\n";
  Result r = with_json(mine);
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("not written by navlab bench"));
  EXPECT_EQ(ReadFile(mine), "{\"notes\": 1}\n");
  EXPECT_EQ(with_json(dir_).code, 2);  // a folder

  const fs::path ours = dir_ / "bench.json";
  ASSERT_EQ(with_json(ours).code, 0);
  r = with_json(ours);  // its own file: replaced
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_TRUE(ReadJson(ours).Has("results"));
}

TEST_F(BenchTest, OnlyAndFilterSelect) {
  ASSERT_TRUE(Loaded("dtqn"));
  Result r = Cli({"bench", "--only", "act", "--filter", "dtqn", "--lengths",
                  "3,5", "--reps", "1", "--warmup", "0"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("act dtqn L=3"), HasSubstr("act dtqn L=5"),
                           Not(HasSubstr("train ")), Not(HasSubstr("env ")),
                           Not(HasSubstr("drqn"))));
  r = Cli({"bench", "--only", "env", "--filter", "square_mwm", "--seconds",
           "0.01"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out,
              AllOf(HasSubstr("env square_mwm"), Not(HasSubstr("circular_mwm")),
                    Not(HasSubstr("dtqn"))));
}

// --precision bf16 reaches the agents (the header says so) and runs.
TEST_F(BenchTest, PrecisionReachesTheAgents) {
  ASSERT_TRUE(Loaded("dtqn"));
  Result r = Cli({"bench", "--only", "train,act", "--filter", "dtqn", "--lengths", "5",
                  "--batch", "64", "--reps", "1", "--warmup", "0", "--precision", "bf16"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, AllOf(HasSubstr("agents' products in bf16"), HasSubstr("train dtqn B=64 L=5"),
                           HasSubstr("act dtqn L=5")));
  r = Cli({"bench", "--only", "act", "--filter", "dtqn", "--lengths", "5", "--reps", "1",
           "--warmup", "0"});
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_THAT(r.out, Not(HasSubstr("agents' products")));
  r = Cli({"bench", "--precision", "fp16"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, AllOf(HasSubstr("--precision"), HasSubstr("fp32"), HasSubstr("bf16")));
}

TEST_F(BenchTest, BadOptionsAreRejected) {
  Result r = Cli({"bench", "--only", "trian"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("did you mean `train`?"));
  for (const std::vector<std::string>& args :
       {std::vector<std::string>{"bench", "--lengths", "0"},
        {"bench", "--lengths", "5,x"},
        {"bench", "--lengths", ""},
        {"bench", "--reps", "0"},
        {"bench", "--reps", "2,3"},
        {"bench", "--warmup", "-1"},
        {"bench", "--batch", "0"},
        {"bench", "--seconds", "0"},
        {"bench", "--robot"}}) {
    EXPECT_EQ(Cli(args).code, 2) << args[1] << " " << args.back();
  }
  r = Cli({"bench", "--only", "train", "--filter", "no such benchmark"});
  EXPECT_EQ(r.code, 2);
  EXPECT_THAT(r.err, HasSubstr("no benchmark matches"));
}

}  // namespace
}  // namespace navlab
