#include "config.h"

#include <fmt/format.h>
#include <toml++/toml.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <set>
#include <sstream>
#include <system_error>
#include <unordered_map>
#include <unordered_set>

#include "navlab/random.h"
#include "run_folder.h"

namespace navlab {

namespace fs = std::filesystem;

namespace {

// --- a TOML tree that keeps its source locations when copied
// ------------------
//
// toml++ drops a node's source region when the node is copied, and variants
// and sweep points each need their own copy of the document, so the file is
// converted once into this tree. Table members keep the order in which their
// keys appear in the file (toml++ tables are sorted by key).

struct Node {
  enum class Kind { kTable, kArray, kInt, kFloat, kBool, kString, kOther };
  Kind kind = Kind::kTable;
  std::string key;           // the member's key inside its table
  SourceLocation where;      // where the value (or table header) is
  SourceLocation key_where;  // where the key is written
  int64_t i = 0;
  double f = 0.0;
  bool b = false;
  std::string s;              // kString; for kOther, the value as TOML text
  std::string other_type;     // kOther: "date", "time" or "date-time"
  std::vector<Node> members;  // kTable
  std::vector<Node> items;    // kArray

  bool IsTable() const { return kind == Kind::kTable; }
  bool IsArray() const { return kind == Kind::kArray; }
};

const std::vector<std::string> kTopKeys = {
    "extends", "experiment", "env",    "encoder", "agent",
    "sweep",   "variant",    "phase",  "arena"};
const std::vector<std::string> kPhaseKeys = {
    "name", "episodes", "learn", "greedy", "trajectory_every", "env", "agent"};
const std::vector<std::string> kExperimentKeys = {
    "name",   "description",      "seeds",           "episodes",
    "output", "trajectory_every", "checkpoint_every"};
const std::vector<std::string> kVariantKeys = {"name", "experiment", "env",
                                               "encoder", "agent", "phase"};

bool Contains(const std::vector<std::string>& list, const std::string& s) {
  return std::find(list.begin(), list.end(), s) != list.end();
}

std::string Join(const std::vector<std::string>& parts, const char* sep) {
  std::string out;
  for (size_t i = 0; i < parts.size(); ++i) {
    if (i) out += sep;
    out += parts[i];
  }
  return out;
}

// "did you mean `x`?" or the list of allowed names.
std::string SuggestHint(const std::string& name,
                        const std::vector<std::string>& allowed) {
  const std::string near = NearestName(name, allowed);
  if (!near.empty()) return fmt::format("did you mean `{}`?", near);
  return "allowed: " + Join(allowed, ", ");
}

SourceLocation Loc(const toml::source_region& r) {
  SourceLocation out;
  if (r.path) out.file = *r.path;
  out.line = static_cast<int>(r.begin.line);
  out.column = static_cast<int>(r.begin.column);
  return out;
}

// "an integer", "a table", ... for messages.
std::string Describe(const Node& n) {
  switch (n.kind) {
    case Node::Kind::kTable:
      return "a table";
    case Node::Kind::kArray:
      return "an array";
    case Node::Kind::kInt:
      return fmt::format("the integer {}", n.i);
    case Node::Kind::kFloat:
      return "the float " + FormatValue(ParamValue(n.f));
    case Node::Kind::kBool:
      return n.b ? "the boolean true" : "the boolean false";
    case Node::Kind::kString:
      return "the string " + FormatValue(ParamValue(n.s));
    case Node::Kind::kOther:
      return "a " + n.other_type + " (" + n.s + ")";
  }
  return "?";
}

// --- nesting depth
// ------------------------------------------------------------------
//
// toml++ builds, walks and destroys its tree recursively, and so do Convert,
// Merge and the writer below: a header or a dotted key nested 20,000 levels
// deep (a 40 KB file) would overflow the stack. So the text is scanned for
// its nesting before toml++ sees it (CheckNesting), and Convert checks the
// depth of every node again, exactly: the scan does not see the level that an
// earlier [[header]] adds to a later [header.sub], so it may count fewer
// levels than there are (never fewer than half), never more; toml++ survives
// twice the limit.
//
// Depth counts the levels of the tree: a top-level key is level 1, each
// header or key segment adds one, an array of tables one more (the array,
// then its element), an inline array or table one per element level.

std::string Abbreviate(std::string_view text) {
  if (text.size() <= 60) return std::string(text);
  return std::string(text.substr(0, 57)) + "...";
}

ConfigError TooDeep(const SourceLocation& where, const std::string& key) {
  return ConfigError(
      where, key,
      fmt::format("`{}` is nested more than {} levels deep", key,
                  kMaxNestingDepth),
      fmt::format("experiment files nest at most {} levels (tables, arrays and "
                  "dotted keys each add one; `variant.0.env.platform_radius` "
                  "is 4)",
                  kMaxNestingDepth));
}

// Throws TooDeep when `text` nests deeper than kMaxNestingDepth. A lexer of
// just enough TOML to know the nesting: comments, the four kinds of strings,
// [headers], [[headers]], dotted keys, inline arrays and tables. Malformed
// text is scanned on as well as it can be (toml++ reports the error),
// counting more levels rather than fewer. `file` names the text in the
// message; with `positions` false it has no line and column (--set).
void CheckNesting(const std::string& text, const std::string& file,
                  bool positions) {
  const size_t n = text.size();
  size_t i = 0;
  int line = 1;
  size_t line_start = 0;
  // the key (or header) of the line being scanned, for the message:
  // text[line_key, line_key_end)
  size_t line_key = 0, line_key_end = 0;
  bool have_line_key = false;
  auto fail = [&](size_t at) {
    SourceLocation where{file, 0, 0};
    if (positions) {
      where.line = line;
      where.column = static_cast<int>(at - std::min(at, line_start)) + 1;
    }
    throw TooDeep(where, Abbreviate(std::string_view(text).substr(
                             line_key, line_key_end - line_key)));
  };
  auto newline = [&](size_t at) {
    ++line;
    line_start = at + 1;
  };
  // Skips the string that starts at text[i] (a quote).
  auto skip_string = [&] {
    const char quote = text[i];
    if (i + 2 < n && text[i + 1] == quote && text[i + 2] == quote) {
      // multi-line; up to two more quotes after the closing three belong to
      // the string
      i += 3;
      while (i < n) {
        if (quote == '"' && text[i] == '\\' && i + 1 < n) {
          if (text[i + 1] == '\n') newline(i + 1);
          i += 2;
        } else if (text[i] == quote && i + 2 < n && text[i + 1] == quote &&
                   text[i + 2] == quote) {
          i += 3;
          for (int extra = 0; extra < 2 && i < n && text[i] == quote; ++extra) {
            ++i;
          }
          return;
        } else {
          if (text[i] == '\n') newline(i);
          ++i;
        }
      }
      return;
    }
    // one line: ends at its quote, or (malformed) at the end of the line
    ++i;
    while (i < n && text[i] != '\n') {
      if (quote == '"' && text[i] == '\\' && i + 1 < n && text[i + 1] != '\n') {
        i += 2;
      } else if (text[i++] == quote) {
        return;
      }
    }
  };
  auto skip_blank = [&] {
    while (i < n && (text[i] == ' ' || text[i] == '\t' || text[i] == '\r')) ++i;
  };
  auto is_delimiter = [](char c) {
    return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '=' ||
           c == '.' || c == '[' || c == ']' || c == '{' || c == '}' ||
           c == '#' || c == ',' || c == '"' || c == '\'';
  };
  // A key or a header's name: segments separated by dots. Returns the depth
  // of its last segment; `depth` is the depth of the table it is in.
  auto key = [&](int depth) {
    const size_t key_start = i;
    if (!have_line_key) line_key = line_key_end = i;  // the line's own key
    while (true) {
      skip_blank();
      if (i >= n) break;
      if (text[i] == '"' || text[i] == '\'') {
        skip_string();
      } else if (!is_delimiter(text[i])) {
        while (i < n && !is_delimiter(text[i])) ++i;
      } else if (text[i] != '.') {
        break;  // '=', ']', the end of the line, or malformed
      }
      const size_t segment_end = i;
      if (!have_line_key) line_key_end = segment_end;
      if (++depth > kMaxNestingDepth) fail(key_start);
      skip_blank();
      if (i >= n || text[i] != '.') break;
      ++i;
    }
    have_line_key = true;
    return depth;
  };

  // What comes next: a key or a header at the start of a line, a key in an
  // inline table, a value, or the end of a value.
  enum class Expect { kLine, kKey, kValue, kNext };
  Expect expect = Expect::kLine;
  int table_depth = 0;    // of the last [header]'s table; 0: the root
  int value_depth = 0;    // of the value expected
  std::vector<int> open;  // the open inline arrays and tables: their depth
  std::vector<bool> open_table;
  while (i < n) {
    const char c = text[i];
    if (c == '\n') {
      newline(i++);
      if (open.empty()) {
        expect = Expect::kLine;
        have_line_key = false;
      }
      continue;
    }
    if (c == ' ' || c == '\t' || c == '\r') {
      ++i;
      continue;
    }
    if (c == '#') {
      while (i < n && text[i] != '\n') ++i;
      continue;
    }
    if (!open.empty() && expect != Expect::kLine &&
        (c == ',' || c == ']' || c == '}')) {
      ++i;
      if (c == ',') {
        expect = open_table.back() ? Expect::kKey : Expect::kValue;
        value_depth = open.back() + 1;
      } else {
        open.pop_back();
        open_table.pop_back();
        expect = Expect::kNext;
      }
      continue;
    }
    switch (expect) {
      case Expect::kLine:
        if (c == '[') {
          const bool array = i + 1 < n && text[i + 1] == '[';
          i += array ? 2 : 1;
          table_depth = key(array ? 1 : 0);
          while (i < n && text[i] == ']') ++i;
          expect = Expect::kNext;
        } else {
          value_depth = key(table_depth);
          if (i < n && text[i] == '=') ++i;
          expect = Expect::kValue;
        }
        break;
      case Expect::kKey:
        value_depth = key(open.back());
        if (i < n && text[i] == '=') ++i;
        expect = Expect::kValue;
        break;
      case Expect::kValue:
      case Expect::kNext:  // malformed: a second value, scanned as one
        if (value_depth > kMaxNestingDepth) fail(i);
        if (c == '[' || c == '{') {
          ++i;
          open.push_back(value_depth);
          open_table.push_back(c == '{');
          expect = c == '{' ? Expect::kKey : Expect::kValue;
          value_depth = open.back() + 1;
        } else if (c == '"' || c == '\'') {
          skip_string();
          expect = Expect::kNext;
        } else {
          // a number, a date, a boolean, or garbage up to the next token
          const size_t start = i;
          while (i < n && text[i] != ',' && text[i] != ']' && text[i] != '}' &&
                 text[i] != '\n' && text[i] != '#' && text[i] != '[' &&
                 text[i] != '{' && text[i] != '"' && text[i] != '\'') {
            ++i;
          }
          if (i == start) ++i;  // a stray character outside any container
          expect = Expect::kNext;
        }
        break;
    }
  }
}

// One level of the path that leads Convert to a node, for messages.
struct PathPart {
  std::string_view key;  // a table member's key; empty for an array element
  size_t index = 0;
};

std::string PathText(const std::vector<PathPart>& path) {
  std::string out;
  for (const PathPart& p : path) {
    if (!out.empty()) out += '.';
    out += p.key.empty() ? std::to_string(p.index) : std::string(p.key);
    if (out.size() > 60) break;
  }
  return Abbreviate(out);
}

// `forced`: the location given to every node (values from --set). `depth`:
// the level of `n` (a document is level 0); `path`: the keys and indices
// that lead to `n`.
Node Convert(const toml::node& n, const SourceLocation* forced, int depth,
             std::vector<PathPart>& path) {
  Node out;
  out.where = forced ? *forced : Loc(n.source());
  if (depth > kMaxNestingDepth) throw TooDeep(out.where, PathText(path));
  auto other = [&](const char* type, const auto& value) {
    out.kind = Node::Kind::kOther;
    out.other_type = type;
    std::ostringstream text;
    text << value;
    out.s = text.str();
  };
  switch (n.type()) {
    case toml::node_type::table:
      out.kind = Node::Kind::kTable;
      out.members.reserve(n.as_table()->size());
      for (auto&& [k, v] : *n.as_table()) {
        path.push_back({k.str(), 0});
        Node child = Convert(v, forced, depth + 1, path);
        path.pop_back();
        child.key = std::string(k.str());
        child.key_where = forced ? *forced : Loc(k.source());
        out.members.push_back(std::move(child));
      }
      std::stable_sort(out.members.begin(), out.members.end(),
                       [](const Node& a, const Node& b) {
                         return std::pair(a.key_where.line,
                                          a.key_where.column) <
                                std::pair(b.key_where.line, b.key_where.column);
                       });
      break;
    case toml::node_type::array: {
      out.kind = Node::Kind::kArray;
      const toml::array& items = *n.as_array();
      out.items.reserve(items.size());
      for (size_t k = 0; k < items.size(); ++k) {
        path.push_back({{}, k});
        out.items.push_back(Convert(items[k], forced, depth + 1, path));
        path.pop_back();
      }
      break;
    }
    case toml::node_type::string:
      out.kind = Node::Kind::kString;
      out.s = n.as_string()->get();
      break;
    case toml::node_type::integer:
      out.kind = Node::Kind::kInt;
      out.i = n.as_integer()->get();
      break;
    case toml::node_type::floating_point:
      out.kind = Node::Kind::kFloat;
      out.f = n.as_floating_point()->get();
      break;
    case toml::node_type::boolean:
      out.kind = Node::Kind::kBool;
      out.b = n.as_boolean()->get();
      break;
    case toml::node_type::date:
      other("date", *n.as_date());
      break;
    case toml::node_type::time:
      other("time", *n.as_time());
      break;
    case toml::node_type::date_time:
      other("date-time", *n.as_date_time());
      break;
    default:
      other("value", "?");
      break;
  }
  return out;
}

// A whole document (`forced` null) or a --set value at level `depth`.
Node Convert(const toml::node& n, const SourceLocation* forced, int depth = 0) {
  std::vector<PathPart> path;
  return Convert(n, forced, depth, path);
}

// --- back to TOML, for Experiment::merged_toml
// -------------------------------------
//
// Written by hand rather than through toml++ (whose tables are sorted) so that
// keys keep their order: reloading the merged document gives the same sweep
// order and trial ids.

bool IsBareKeyChar(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') ||
         (c >= '0' && c <= '9') || c == '_' || c == '-';
}

std::string QuoteString(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\r':
        out += "\\r";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20 || c == 0x7f) {
          out += fmt::format("\\u{:04X}", static_cast<unsigned char>(c));
        } else {
          out += c;
        }
    }
  }
  return out + "\"";
}

std::string KeyText(const std::string& key) {
  if (!key.empty() && std::all_of(key.begin(), key.end(), IsBareKeyChar)) {
    return key;
  }
  return QuoteString(key);
}

bool IsArrayOfTables(const Node& n) {
  return n.IsArray() && !n.items.empty() &&
         std::all_of(n.items.begin(), n.items.end(),
                     [](const Node& item) { return item.IsTable(); });
}

std::string InlineValue(const Node& n) {
  switch (n.kind) {
    case Node::Kind::kInt:
      return fmt::format("{}", n.i);
    case Node::Kind::kFloat:
      return FormatValue(ParamValue(n.f));
    case Node::Kind::kBool:
      return n.b ? "true" : "false";
    case Node::Kind::kString:
      return QuoteString(n.s);
    case Node::Kind::kOther:
      return n.s;
    case Node::Kind::kArray: {
      std::vector<std::string> items;
      for (const Node& item : n.items) items.push_back(InlineValue(item));
      return "[" + Join(items, ", ") + "]";
    }
    case Node::Kind::kTable: {
      std::vector<std::string> members;
      for (const Node& m : n.members) {
        members.push_back(KeyText(m.key) + " = " + InlineValue(m));
      }
      return members.empty() ? "{}" : "{ " + Join(members, ", ") + " }";
    }
  }
  return "";
}

// The key/value lines of `table`, then its sub-tables and arrays of tables
// under headers; `path` is the header path of `table`.
void WriteTable(std::string& out, const Node& table, const std::string& path) {
  for (const Node& m : table.members) {
    if (m.IsTable() || IsArrayOfTables(m)) continue;
    out += KeyText(m.key) + " = " + InlineValue(m) + "\n";
  }
  for (const Node& m : table.members) {
    const std::string sub =
        path.empty() ? KeyText(m.key) : path + "." + KeyText(m.key);
    if (m.IsTable()) {
      out += "\n[" + sub + "]\n";
      WriteTable(out, m, sub);
    } else if (IsArrayOfTables(m)) {
      for (const Node& item : m.items) {
        out += "\n[[" + sub + "]]\n";
        WriteTable(out, item, sub);
      }
    }
  }
}

std::string Serialise(const Node& doc) {
  std::string out;
  WriteTable(out, doc, "");
  if (!out.empty() && out[0] == '\n') out.erase(0, 1);
  return out;
}

// --- tree operations
// --------------------------------------------------------------

const Node* Find(const Node& table, const std::string& key) {
  for (const Node& m : table.members) {
    if (m.key == key) return &m;
  }
  return nullptr;
}

Node* Find(Node& table, const std::string& key) {
  for (Node& m : table.members) {
    if (m.key == key) return &m;
  }
  return nullptr;
}

void Remove(Node& table, const std::string& key) {
  auto& m = table.members;
  m.erase(std::remove_if(m.begin(), m.end(),
                         [&](const Node& n) { return n.key == key; }),
          m.end());
}

// "0", "12": a chain index written as a key (encoder.1.noise).
bool ParseIndex(const std::string& s, size_t& index) {
  if (s.empty() || s.size() > 6) return false;
  if (!std::all_of(s.begin(), s.end(),
                   [](char c) { return c >= '0' && c <= '9'; })) {
    return false;
  }
  index = std::stoul(s);
  return true;
}

bool AllIndexKeys(const Node& table) {
  if (table.members.empty()) return false;
  size_t unused = 0;
  return std::all_of(table.members.begin(), table.members.end(),
                     [&](const Node& m) { return ParseIndex(m.key, unused); });
}

// The keys of `table`, comma-separated (the first few).
std::string KeyList(const Node& table) {
  std::string out;
  size_t shown = 0;
  for (const Node& m : table.members) {
    if (++shown > 5) return out + ", ...";
    out += (out.empty() ? "" : ", ") + m.key;
  }
  return out;
}

std::string Child(const std::string& prefix, const std::string& key) {
  return prefix.empty() ? key : prefix + "." + key;
}

// Deep merge: tables merge key by key, anything else is replaced by the
// overlay's value. A table whose keys are all indices merged over an array
// merges into the array's elements (`encoder.1.noise = 0.1` over a chain).
// `prefix`: the dotted key of `base`, for messages.
void Merge(Node& base, const Node& overlay, const std::string& prefix) {
  // Find is linear: with many keys on both sides, look them up in an index
  // instead, so that merging stays linear in the size of the tables.
  std::unordered_map<std::string, size_t> index;
  const bool indexed = base.members.size() * overlay.members.size() > 1024;
  if (indexed) {
    for (size_t k = 0; k < base.members.size(); ++k) {
      index.emplace(base.members[k].key, k);
    }
  }
  for (const Node& om : overlay.members) {
    Node* bm = nullptr;
    if (indexed) {
      if (auto it = index.find(om.key); it != index.end()) {
        bm = &base.members[it->second];
      }
    } else {
      bm = Find(base, om.key);
    }
    if (!bm) {
      if (indexed) index.emplace(om.key, base.members.size());
      base.members.push_back(om);
    } else if (bm->IsTable() && om.IsTable()) {
      Merge(*bm, om, Child(prefix, om.key));
    } else if (bm->IsArray() && om.IsTable() && AllIndexKeys(om)) {
      const std::string path = Child(prefix, om.key);
      for (const Node& im : om.members) {
        size_t element = 0;
        ParseIndex(im.key, element);
        if (element >= bm->items.size()) {
          throw ConfigError(
              im.key_where, Child(path, im.key),
              fmt::format("`{}` has no element {}", path, element),
              fmt::format("`{}` has {} element(s), numbered from 0", path,
                          bm->items.size()));
        }
        Node& item = bm->items[element];
        if (item.IsTable() && im.IsTable()) {
          Merge(item, im, Child(path, im.key));
        } else {
          item = im;
          item.key.clear();
        }
      }
    } else {
      *bm = om;
    }
  }
}

// `base` merged with `overlay`, as Merge(copy of base, overlay) gives it,
// without copying the parts of `base` that `overlay` replaces: a variant that
// replaces experiment.seeds does not copy the file's seed list first.
Node MergedCopy(const Node& base, const Node& overlay,
                const std::string& prefix) {
  if (overlay.members.empty()) return base;
  std::unordered_map<std::string_view, const Node*> over;
  over.reserve(overlay.members.size());
  for (const Node& om : overlay.members) over.emplace(om.key, &om);
  Node out;
  out.kind = base.kind;
  out.key = base.key;
  out.where = base.where;
  out.key_where = base.key_where;
  out.items = base.items;
  out.members.reserve(base.members.size() + overlay.members.size());
  std::unordered_set<std::string_view> merged;
  for (const Node& bm : base.members) {
    auto it = over.find(bm.key);
    if (it == over.end()) {
      out.members.push_back(bm);
      continue;
    }
    const Node& om = *it->second;
    merged.insert(om.key);
    if (bm.IsTable() && om.IsTable()) {
      out.members.push_back(MergedCopy(bm, om, Child(prefix, om.key)));
    } else if (bm.IsArray() && om.IsTable() && AllIndexKeys(om)) {
      // element-wise, as Merge does it
      Node one;
      one.members.push_back(bm);
      Node overlay_one;
      overlay_one.members.push_back(om);
      Merge(one, overlay_one, prefix);
      out.members.push_back(std::move(one.members.front()));
    } else {
      out.members.push_back(om);
    }
  }
  for (const Node& om : overlay.members) {
    if (!merged.count(om.key)) out.members.push_back(om);
  }
  return out;
}

// A table holding `value` at `path`, every level located at `where`.
Node OverlayFor(const std::vector<std::string>& path, const Node& value,
                const SourceLocation& where) {
  Node root;
  Node* current = &root;
  for (size_t k = 0; k + 1 < path.size(); ++k) {
    Node level;
    level.key = path[k];
    level.where = where;
    level.key_where = where;
    current->members.push_back(std::move(level));
    current = &current->members.back();
  }
  Node leaf = value;
  leaf.key = path.back();
  leaf.key_where = where;
  current->members.push_back(std::move(leaf));
  return root;
}

// --- loading files
// ---------------------------------------------------------------------

struct ChainEntry {
  fs::path canonical;
  std::string display;
};

fs::path Canonical(const fs::path& p) {
  std::error_code ec;
  fs::path out = fs::weakly_canonical(p, ec);
  if (ec) out = fs::absolute(p, ec).lexically_normal();
  return out;
}

// The files of one LoadExperiment: the `extends` chain being loaded (for
// cycles) and every file loaded so far, merged with its bases, by canonical
// path. A file that several others extend (a diamond, or a chain naming each
// file twice) is read, parsed and merged once.
struct FileLoader {
  std::vector<ChainEntry> chain;
  std::map<fs::path, Node> loaded;
};

// Loads `path` and its bases, merged. `referenced_from`: the `extends` value
// naming this file, or null for the file given on the command line. The
// result lives in `loader.loaded`.
Node& LoadTree(const fs::path& path, FileLoader& loader,
               const SourceLocation* referenced_from) {
  const fs::path canonical = Canonical(path);
  if (auto it = loader.loaded.find(canonical); it != loader.loaded.end()) {
    // Loaded (with all its bases) without a cycle, so no file of the
    // current chain is among its bases.
    return it->second;
  }
  const std::string display = path.string();
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    if (referenced_from) {
      throw ConfigError(
          *referenced_from, "extends",
          fmt::format("base file `{}` not found", display),
          "paths in `extends` are relative to the file that names them");
    }
    throw ConfigError(
        SourceLocation{display, 0, 0}, "",
        fmt::format(
            "cannot read experiment file `{}`: {}", display,
            fs::exists(path, ec) ? "not a regular file" : "no such file"),
        "check the path");
  }
  std::ifstream in(path, std::ios::binary);
  std::stringstream content;
  content << in.rdbuf();
  if (!in) {
    throw ConfigError(
        referenced_from ? *referenced_from : SourceLocation{display, 0, 0}, "",
        fmt::format("cannot read `{}`", display),
        "check the file's permissions");
  }

  const std::string text = std::move(content).str();  // no copy
  CheckNesting(text, display, true);
  Node doc;
  {
    toml::table table;
    try {
      table = toml::parse(text, std::string(display));
    } catch (const toml::parse_error& e) {
      SourceLocation where = Loc(e.source());
      if (where.file.empty()) where.file = display;
      throw ConfigError(
          where, "", std::string(e.description()),
          "the file is not valid TOML (https://toml.io/en/v1.0.0)");
    }
    doc = Convert(table, nullptr);
  }

  Node merged;
  if (const Node* extends = Find(doc, "extends")) {
    std::vector<const Node*> names;
    if (extends->kind == Node::Kind::kString) {
      names.push_back(extends);
    } else if (extends->IsArray()) {
      for (const Node& item : extends->items) names.push_back(&item);
    }
    const bool ok =
        (extends->kind == Node::Kind::kString || extends->IsArray()) &&
        std::all_of(names.begin(), names.end(), [](const Node* n) {
          return n->kind == Node::Kind::kString;
        });
    if (!ok) {
      throw ConfigError(
          extends->where, "extends",
          fmt::format("`extends` must be a file name or an array of file "
                      "names, got {}",
                      Describe(*extends)),
          "e.g. extends = [\"base.toml\"]");
    }
    if (names.size() > static_cast<size_t>(kMaxExtendsDepth)) {
      throw ConfigError(extends->where, "extends",
                        fmt::format("`extends` names {} files, more than {}",
                                    names.size(), kMaxExtendsDepth),
                        "merge some of the bases into one file");
    }
    loader.chain.push_back({canonical, display});
    for (const Node* name : names) {
      fs::path base = name->s;
      if (base.is_relative()) base = path.parent_path() / base;
      base = base.lexically_normal();
      const fs::path base_canonical = Canonical(base);
      for (const ChainEntry& entry : loader.chain) {
        if (entry.canonical == base_canonical) {
          std::vector<std::string> files;
          for (const ChainEntry& e : loader.chain) files.push_back(e.display);
          files.push_back(base.string());
          throw ConfigError(
              name->where, "extends", "`extends` cycle: " + Join(files, " -> "),
              "a file cannot extend itself, directly or through its bases");
        }
      }
      if (loader.chain.size() >= static_cast<size_t>(kMaxExtendsDepth)) {
        throw ConfigError(
            name->where, "extends",
            fmt::format("the `extends` chain is more than {} files deep",
                        kMaxExtendsDepth),
            "extend fewer levels of base files");
      }
      Merge(merged, LoadTree(base, loader, &name->where), "");
    }
    loader.chain.pop_back();
    Remove(doc, "extends");
    Merge(merged, doc, "");
  } else {
    merged = std::move(doc);
  }
  return loader.loaded.emplace(canonical, std::move(merged)).first->second;
}

// --- --set
// ---------------------------------------------------------------------------

// Every node of a --set value carries this location: a long argument is
// abbreviated, so that a value of many elements does not hold as many copies
// of the whole argument.
SourceLocation SetLocation(const std::string& arg) {
  return SourceLocation{"--set " + Abbreviate(arg), 0, 0};
}

std::string Trim(const std::string& s) {
  const auto first = s.find_first_not_of(" \t");
  if (first == std::string::npos) return "";
  const auto last = s.find_last_not_of(" \t");
  return s.substr(first, last - first + 1);
}

// A TOML dotted key: bare, "basic" or 'literal' segments separated by dots.
std::vector<std::string> ParseDottedKey(const std::string& text,
                                        const SourceLocation& where) {
  std::vector<std::string> out;
  size_t i = 0;
  const size_t n = text.size();
  auto fail = [&](const std::string& why) {
    return ConfigError(where, text, fmt::format("bad key `{}`: {}", text, why),
                       "write the key as in the file: section.key, e.g. "
                       "env.platform_radius");
  };
  auto skip_space = [&] {
    while (i < n && (text[i] == ' ' || text[i] == '\t')) ++i;
  };
  while (true) {
    skip_space();
    if (i >= n) throw fail("empty key part");
    std::string segment;
    if (text[i] == '"' || text[i] == '\'') {
      const char quote = text[i++];
      bool closed = false;
      while (i < n) {
        char c = text[i++];
        if (c == quote) {
          closed = true;
          break;
        }
        if (quote == '"' && c == '\\' && i < n) c = text[i++];
        segment += c;
      }
      if (!closed) throw fail("unterminated quote");
    } else {
      while (i < n && IsBareKeyChar(text[i])) segment += text[i++];
      if (segment.empty()) {
        throw fail(fmt::format("unexpected character `{}`", text[i]));
      }
    }
    out.push_back(std::move(segment));
    skip_space();
    if (i >= n) break;
    if (text[i] != '.') {
      throw fail(fmt::format("unexpected character `{}`", text[i]));
    }
    ++i;
  }
  return out;
}

struct Override {
  std::string arg;
  std::vector<std::string> path;
  std::string key;  // path joined with dots, for messages
  Node value;
  SourceLocation where;
};

// Splits "key=value" at the first '=' outside quotes and parses both halves.
Override ParseOverride(const std::string& arg) {
  Override out;
  out.arg = arg;
  out.where = SetLocation(arg);
  char quote = 0;
  size_t eq = std::string::npos;
  for (size_t i = 0; i < arg.size(); ++i) {
    const char c = arg[i];
    if (quote) {
      if (c == quote) quote = 0;
    } else if (c == '"' || c == '\'') {
      quote = c;
    } else if (c == '=') {
      eq = i;
      break;
    }
  }
  if (eq == std::string::npos) {
    throw ConfigError(out.where, arg,
                      fmt::format("`{}` is not of the form key=value", arg),
                      "e.g. --set env.platform_radius=0.5");
  }
  out.path = ParseDottedKey(arg.substr(0, eq), out.where);
  out.key = Join(out.path, ".");
  if (out.path.size() > static_cast<size_t>(kMaxNestingDepth)) {
    throw TooDeep(out.where, Abbreviate(out.key));
  }
  const std::string text = Trim(arg.substr(eq + 1));
  bool parsed = false;
  try {
    const std::string line = "v = " + text;
    try {
      CheckNesting(line, out.where.file, false);
    } catch (const ConfigError&) {
      throw TooDeep(out.where, Abbreviate(out.key));  // not `v`
    }
    toml::table t = toml::parse(line, std::string(out.where.file));
    if (t.size() == 1 && t.contains("v")) {
      out.value =
          Convert(*t.get("v"), &out.where, static_cast<int>(out.path.size()));
      parsed = true;
    }
  } catch (const toml::parse_error& e) {
    // Text that was meant as a TOML array, table or quoted string is an
    // error; anything else is taken as a plain string below.
    if (!text.empty() &&
        std::string("[{\"'").find(text[0]) != std::string::npos) {
      throw ConfigError(
          out.where, out.key,
          fmt::format("cannot parse the value of `{}`: {}", out.key,
                      e.description()),
          "the value is read as TOML, e.g. [1, 2], 0.5, true, \"text\"; "
          "quote the argument for the shell");
    }
  }
  if (!parsed) {
    out.value = Node{};
    out.value.kind = Node::Kind::kString;
    out.value.s = text;
    out.value.where = out.where;
  }
  return out;
}

void ApplyOverrides(Node& doc, const std::vector<Override>& overrides) {
  for (const Override& o : overrides) {
    Merge(doc, OverlayFor(o.path, o.value, o.where), "");
  }
}

// --- values
// ------------------------------------------------------------------------

// A plugin parameter value; `key` is the full dotted key for messages.
ParamValue ToParamValue(const Node& n, const std::string& key) {
  const char* kFlat =
      "plugin parameters are integers, floats, booleans, strings or arrays of "
      "one of those";
  switch (n.kind) {
    case Node::Kind::kInt:
      return n.i;
    case Node::Kind::kFloat:
      return n.f;
    case Node::Kind::kBool:
      return n.b;
    case Node::Kind::kString:
      return n.s;
    case Node::Kind::kTable:
      throw ConfigError(n.where, key,
                        fmt::format("`{}` is a table; {}", key, kFlat),
                        "plugin parameters are flat: write `name = value` "
                        "directly in the plugin's table");
    case Node::Kind::kOther:
      throw ConfigError(n.where, key,
                        fmt::format("`{}` is {}; {}", key, Describe(n), kFlat),
                        "quote it to pass it as a string");
    case Node::Kind::kArray:
      break;
  }
  if (n.items.empty()) return std::vector<double>{};
  bool any_float = false;
  const Node& first = n.items.front();
  auto category = [](const Node& item) {
    switch (item.kind) {
      case Node::Kind::kInt:
      case Node::Kind::kFloat:
        return 0;
      case Node::Kind::kString:
        return 1;
      default:
        return 2;
    }
  };
  for (size_t k = 0; k < n.items.size(); ++k) {
    const Node& item = n.items[k];
    if (item.kind == Node::Kind::kBool) {
      throw ConfigError(item.where, key,
                        fmt::format("`{}` is an array of booleans, which "
                                    "plugin parameters cannot be",
                                    key),
                        kFlat);
    }
    if (category(item) == 2) {
      throw ConfigError(
          item.where, key,
          fmt::format("element {} of `{}` is {}; {}", k, key, Describe(item),
                      kFlat),
          "plugin parameters are flat: no nested arrays or tables");
    }
    if (category(item) != category(first)) {
      throw ConfigError(
          item.where, key,
          fmt::format("`{}` mixes {} and {}", key, Describe(first),
                      Describe(item)),
          "the elements of an array must all be numbers or all be strings");
    }
    any_float = any_float || item.kind == Node::Kind::kFloat;
  }
  if (first.kind == Node::Kind::kString) {
    std::vector<std::string> out;
    for (const Node& item : n.items) out.push_back(item.s);
    return out;
  }
  if (any_float) {
    std::vector<double> out;
    for (const Node& item : n.items) {
      out.push_back(item.kind == Node::Kind::kFloat
                        ? item.f
                        : static_cast<double>(item.i));
    }
    return out;
  }
  std::vector<int64_t> out;
  for (const Node& item : n.items) out.push_back(item.i);
  return out;
}

// Experiment and variant names become folder names.
bool IsSafeName(const std::string& s) {
  if (s.empty() || s == "." || s == "..") return false;
  return std::all_of(s.begin(), s.end(),
                     [](char c) { return IsBareKeyChar(c) || c == '.'; });
}

// Experiment and variant names become folder names, which file systems
// limit to 255 bytes (NAME_MAX).
ConfigError NameTooLong(const Node& name, const std::string& key,
                        const char* what) {
  return ConfigError(
      name.where, key,
      fmt::format("{} name \"{}\" is {} bytes long; it names a folder, at most "
                  "{} bytes",
                  what, Abbreviate(name.s), name.s.size(), kMaxNameBytes),
      "shorten it (put prose in [experiment] description)");
}

// --- the document -> settings and components
// ----------------------------------------

struct Parts {
  ExperimentSettings settings;
  ComponentConfig env;
  std::vector<ComponentConfig> encoders;
  ComponentConfig agent;
  std::vector<PhaseConfig> phases;
};

[[noreturn]] void TypeError(const Node& n, const std::string& key,
                            const std::string& expected,
                            const std::string& example) {
  throw ConfigError(
      n.where, key,
      fmt::format("`{}` must be {}, got {}", key, expected, Describe(n)),
      "expected " + expected + ", e.g. " + example);
}

ExperimentSettings ExtractSettings(const Node* table,
                                   const SourceLocation& file) {
  if (!table) {
    throw ConfigError(file, "experiment", "missing [experiment] table",
                      "add one with at least a name, e.g. [experiment] "
                      "name = \"random-baseline\"");
  }
  if (!table->IsTable()) {
    TypeError(*table, "experiment", "a table",
              "[experiment] name = \"random-baseline\"");
  }
  ExperimentSettings out;
  bool has_name = false;
  for (const Node& m : table->members) {
    const std::string key = "experiment." + m.key;
    if (m.key == "name" || m.key == "description" || m.key == "output") {
      if (m.kind != Node::Kind::kString) {
        TypeError(m, key, "a string",
                  m.key == "output" ? "output = \"runs/baseline\""
                                    : m.key + " = \"random-baseline\"");
      }
      if (m.key == "name") {
        if (m.s.size() > kMaxNameBytes) throw NameTooLong(m, key, "experiment");
        if (!IsSafeName(m.s)) {
          throw ConfigError(
              m.where, key,
              fmt::format("experiment name {} is not a valid folder name",
                          FormatValue(ParamValue(m.s))),
              "use letters, digits, '_', '-' and '.' only (put prose in "
              "`description`)");
        }
        out.name = m.s;
        has_name = true;
      } else if (m.key == "description") {
        out.description = m.s;
      } else {
        if (m.s.empty()) {
          throw ConfigError(m.where, key, "`experiment.output` is empty",
                            "name the results' folder, e.g. output = "
                            "\"runs/baseline\", or leave the key out for "
                            "runs/<name>");
        }
        out.output = m.s;
      }
    } else if (m.key == "episodes" || m.key == "trajectory_every" ||
               m.key == "checkpoint_every") {
      const bool episodes = m.key == "episodes";
      const int64_t min = episodes ? 1 : 0;
      const std::string expected = fmt::format("an integer >= {}", min);
      const std::string example = m.key + (episodes ? " = 100" : " = 10");
      if (m.kind != Node::Kind::kInt) TypeError(m, key, expected, example);
      // Episode counters are ints in the runner and in episodes.csv.
      constexpr int64_t kMax = 1'000'000'000;
      if (m.i < min || m.i > kMax) {
        const char* hint =
            episodes ? "e.g. episodes = 100"
            : m.key == "trajectory_every"
                ? "0 writes no trajectories; k > 0 every k-th episode"
                : "0 saves the agent only at the end of the trial; k > 0 "
                  "also after every k-th episode";
        throw ConfigError(m.where, key,
                          fmt::format("`{}` must be {} and at most {}, got {}",
                                      key, expected, kMax, m.i),
                          hint);
      }
      if (episodes) {
        out.episodes = m.i;
      } else if (m.key == "trajectory_every") {
        out.trajectory_every = m.i;
      } else {
        out.checkpoint_every = m.i;
      }
    } else if (m.key == "seeds") {
      const char* expected = "a non-empty array of distinct integers >= 0";
      const char* example = "seeds = [0, 1, 2, 3, 4]";
      if (!m.IsArray()) TypeError(m, key, expected, example);
      if (m.items.empty()) {
        throw ConfigError(
            m.where, key, "`experiment.seeds` is empty",
            std::string("every trial runs once per seed: ") + example);
      }
      out.seeds.clear();
      std::set<uint64_t> seen;
      for (const Node& item : m.items) {
        if (item.kind != Node::Kind::kInt) {
          throw ConfigError(
              item.where, key,
              fmt::format("`{}` must hold integers, got {}", key,
                          Describe(item)),
              fmt::format("expected {}, e.g. {}", expected, example));
        }
        if (item.i < 0) {
          throw ConfigError(
              item.where, key,
              fmt::format("`{}`: seed {} is negative", key, item.i),
              fmt::format("expected {}, e.g. {}", expected, example));
        }
        const auto seed = static_cast<uint64_t>(item.i);
        if (!seen.insert(seed).second) {
          throw ConfigError(
              item.where, key,
              fmt::format("`{}`: seed {} is listed twice", key, item.i),
              "each seed names one trial; list it once");
        }
        out.seeds.push_back(seed);
      }
    } else {
      throw ConfigError(m.key_where, key,
                        fmt::format("unknown key `{}` in [experiment]", m.key),
                        SuggestHint(m.key, kExperimentKeys));
    }
  }
  if (!has_name) {
    throw ConfigError(table->where, "experiment.name",
                      "[experiment] has no `name`",
                      "name the experiment, e.g. name = \"random-baseline\"");
  }
  return out;
}

const char* ExamplePlugin(const std::string& section) {
  if (section == "env") return "circular_mwm";
  if (section == "agent") return "random";
  return "sightlines_raw";
}

// One plugin table; `key` is "env", "agent", "encoder" or "encoder.<i>".
ComponentConfig ExtractComponent(const Node& table, const std::string& key,
                                 const std::string& section, bool require) {
  ComponentConfig out;
  out.table_where = table.where;
  if (!table.IsTable()) {
    TypeError(
        table, key, "a table",
        fmt::format("[{}] plugin = \"{}\"", section, ExamplePlugin(section)));
  }
  for (const Node& m : table.members) {
    const std::string full = key + "." + m.key;
    if (m.key == "plugin") {
      if (m.kind != Node::Kind::kString || m.s.empty()) {
        TypeError(m, full, "a plugin name (a non-empty string)",
                  fmt::format("plugin = \"{}\"", ExamplePlugin(section)));
      }
      out.plugin = m.s;
      out.plugin_where = m.where;
    } else {
      out.params[m.key] = UserValue{ToParamValue(m, full), m.where};
    }
  }
  if (out.plugin.empty() && require) {
    throw ConfigError(
        table.where, key + ".plugin", fmt::format("`{}` has no `plugin`", key),
        fmt::format("name the plugin, e.g. plugin = \"{}\"; `navlab plugins` "
                    "lists them",
                    ExamplePlugin(section)));
  }
  return out;
}

// The [[phase]] list; `episodes` is [experiment].episodes as the file (or
// --set) gave it, null when it was left at its default; `file` the file named
// on the command line. A count from a base file (extends) gives way to the
// phases; one from the file itself or --set must equal their sum.
std::vector<PhaseConfig> ExtractPhases(const Node& list, const Node* episodes,
                                       const SourceLocation& file) {
  const char* example =
      "[[phase]] name = \"acquisition\" episodes = 3000 (one [[phase]] per "
      "phase, in order)";
  if (list.IsTable() && AllIndexKeys(list)) {
    throw ConfigError(
        list.where, "phase",
        "an override indexes `phase` by number, but there is no [[phase]] "
        "list to index",
        "the experiment has one phase unless it declares [[phase]] tables; "
        "change its length with experiment.episodes, or add [[phase]] "
        "tables to the file");
  }
  if (list.IsTable()) {
    throw ConfigError(
        list.where, "phase",
        fmt::format("`phase` must be an array of tables, got a table (keys: "
                    "{})",
                    KeyList(list)),
        "phases are numbered from 0, not named: e.g. phase.1.episodes = 10 "
        "for the second [[phase]]");
  }
  if (!list.IsArray()) TypeError(list, "phase", "an array of tables", example);
  std::vector<PhaseConfig> out;
  std::set<std::string> names;
  int64_t total = 0;
  for (size_t k = 0; k < list.items.size(); ++k) {
    const Node& item = list.items[k];
    const std::string key = fmt::format("phase.{}", k);
    if (!item.IsTable()) TypeError(item, key, "a table", example);
    PhaseConfig phase;
    phase.where = item.where;
    bool has_episodes = false;
    for (const Node& m : item.members) {
      const std::string full = key + "." + m.key;
      if (m.key == "name") {
        if (m.kind != Node::Kind::kString) {
          TypeError(m, full, "a string", "name = \"probe\"");
        }
        if (!IsSafeName(m.s) || m.s.size() > 100) {
          throw ConfigError(
              m.where, full,
              fmt::format("phase name {} is not a valid name",
                          FormatValue(ParamValue(m.s))),
              "use up to 100 letters, digits, '_', '-' and '.'");
        }
        if (!names.insert(m.s).second) {
          throw ConfigError(m.where, full,
                            fmt::format("duplicate phase name \"{}\"", m.s),
                            "every phase of a trial needs its own name");
        }
        phase.name = m.s;
      } else if (m.key == "episodes") {
        constexpr int64_t kMax = 1'000'000'000;
        if (m.kind != Node::Kind::kInt || m.i < 1 || m.i > kMax) {
          throw ConfigError(
              m.where, full,
              fmt::format("`{}` must be an integer in [1, {}], got {}", full,
                          kMax, Describe(m)),
              "e.g. episodes = 10");
        }
        phase.episodes = m.i;
        has_episodes = true;
      } else if (m.key == "trajectory_every") {
        if (m.kind != Node::Kind::kInt || m.i < 0 || m.i > 1'000'000'000) {
          throw ConfigError(
              m.where, full,
              fmt::format("`{}` must be an integer in [0, 1000000000], got {}",
                          full, Describe(m)),
              "0 writes no trajectories in this phase; k > 0 every k-th "
              "episode of the phase, from its first");
        }
        phase.trajectory_every = m.i;
      } else if (m.key == "learn" || m.key == "greedy") {
        if (m.kind != Node::Kind::kBool) {
          TypeError(m, full, "a boolean", m.key + " = false");
        }
        (m.key == "learn" ? phase.learn : phase.greedy) = m.b;
      } else if (m.key == "env" || m.key == "agent") {
        if (!m.IsTable()) {
          TypeError(m, full, "a table of parameters",
                    m.key == "env" ? "env.platform_present = false"
                                   : "agent.epsilon_end = 0.0");
        }
        auto& params = m.key == "env" ? phase.env : phase.agent;
        for (const Node& v : m.members) {
          const std::string param = full + "." + v.key;
          if (v.key == "plugin") {
            throw ConfigError(v.key_where, param,
                              "a phase cannot change the plugin",
                              "phases change parameters of the trial's "
                              "plugins; compare plugins with [[variant]]");
          }
          params[v.key] = UserValue{ToParamValue(v, param), v.where};
        }
      } else {
        throw ConfigError(m.key_where, full,
                          fmt::format("unknown key `{}` in [[phase]]", m.key),
                          SuggestHint(m.key, kPhaseKeys));
      }
    }
    if (phase.name.empty()) {
      throw ConfigError(item.where, key + ".name",
                        fmt::format("phase {} has no `name`", k),
                        "name every phase, e.g. name = \"probe\"");
    }
    if (!has_episodes) {
      throw ConfigError(item.where, key + ".episodes",
                        fmt::format("phase \"{}\" has no `episodes`",
                                    phase.name),
                        "give its length, e.g. episodes = 10");
    }
    if (!phase.learn && phase.greedy) {
      // greedy already means no learning; say it once
      throw ConfigError(item.where, key + ".learn",
                        "`learn = false` and `greedy = true` together",
                        "greedy = true alone acts greedily without learning; "
                        "learn = false alone acts as in training, frozen");
    }
    total += phase.episodes;
    out.push_back(std::move(phase));
  }
  if (out.empty()) {
    throw ConfigError(list.where, "phase", "`phase` is an empty array",
                      "leave [[phase]] out for a single phase, or add one");
  }
  const bool own = episodes && (episodes->where.file == file.file ||
                                episodes->where.file.rfind("--set", 0) == 0);
  if (own && episodes->kind == Node::Kind::kInt && episodes->i != total) {
    throw ConfigError(
        episodes->where, "experiment.episodes",
        fmt::format("`experiment.episodes` = {} but the phases add up to {}",
                    episodes->i, total),
        "with [[phase]], each phase gives its episodes (--set "
        "phase.0.episodes=N changes the first); remove experiment.episodes or "
        "set it to their sum");
  }
  if (total > 1'000'000'000) {
    throw ConfigError(list.where, "phase",
                      fmt::format("the phases add up to {} episodes", total),
                      "at most 1,000,000,000 episodes per trial");
  }
  return out;
}

// Checks the whole document and extracts what the trials need. Without
// `require_components` (a file with variants, checked before they are
// merged in), [env], [agent] and their `plugin` may be missing.
Parts Extract(const Node& doc, const SourceLocation& file,
              bool require_components) {
  for (const Node& m : doc.members) {
    if (!Contains(kTopKeys, m.key)) {
      throw ConfigError(m.key_where, m.key,
                        fmt::format("unknown section `{}`", m.key),
                        SuggestHint(m.key, kTopKeys));
    }
  }
  Parts out;
  out.settings = ExtractSettings(Find(doc, "experiment"), file);
  if (const Node* phases = Find(doc, "phase")) {
    const Node* experiment = Find(doc, "experiment");
    out.phases = ExtractPhases(
        *phases, experiment && experiment->IsTable()
                     ? Find(*experiment, "episodes")
                     : nullptr,
        file);
    out.settings.episodes = 0;
    for (const PhaseConfig& p : out.phases) out.settings.episodes += p.episodes;
  }
  for (const char* section : {"env", "agent"}) {
    ComponentConfig& c = std::string(section) == "env" ? out.env : out.agent;
    if (const Node* table = Find(doc, section)) {
      c = ExtractComponent(*table, section, section, require_components);
    } else if (require_components) {
      throw ConfigError(
          file, section, fmt::format("missing [{}] table", section),
          fmt::format("add one naming the plugin, e.g. [{}] plugin = \"{}\"",
                      section, ExamplePlugin(section)));
    }
  }
  if (const Node* encoder = Find(doc, "encoder")) {
    if (encoder->IsTable()) {
      out.encoders.push_back(
          ExtractComponent(*encoder, "encoder", "encoder", true));
    } else if (encoder->IsArray()) {
      for (size_t k = 0; k < encoder->items.size(); ++k) {
        out.encoders.push_back(ExtractComponent(
            encoder->items[k], fmt::format("encoder.{}", k), "encoder", true));
      }
    } else {
      TypeError(*encoder, "encoder", "a table or an array of tables",
                "[encoder] plugin = \"sightlines_raw\", or one "
                "[[encoder]] per stage of a chain");
    }
  }
  return out;
}

// --- variants
// ---------------------------------------------------------------------

struct Variant {
  std::string name;
  SourceLocation where;  // of the name
  Node overlay;  // the variant's table without `name`
};

std::vector<Variant> ParseVariants(const Node* list) {
  std::vector<Variant> out;
  if (!list) return out;
  if (!list->IsArray()) {
    TypeError(*list, "variant", "an array of tables",
              "[[variant]] name = \"square\" (one [[variant]] per "
              "alternative)");
  }
  std::map<std::string, SourceLocation> seen;
  for (size_t k = 0; k < list->items.size(); ++k) {
    const Node& item = list->items[k];
    const std::string key = fmt::format("variant.{}", k);
    if (!item.IsTable()) {
      TypeError(item, key, "a table", "[[variant]] name = \"square\"");
    }
    const Node* name = Find(item, "name");
    if (!name) {
      throw ConfigError(item.where, key + ".name",
                        fmt::format("variant {} has no `name`", k),
                        "every [[variant]] needs a unique name, e.g. name = "
                        "\"square\"");
    }
    if (name->kind != Node::Kind::kString) {
      TypeError(*name, key + ".name", "a string", "name = \"square\"");
    }
    if (name->s.size() > kMaxNameBytes) {
      throw NameTooLong(*name, key + ".name", "variant");
    }
    if (!IsSafeName(name->s)) {
      throw ConfigError(
          name->where, key + ".name",
          fmt::format("variant name {} is not a valid folder name",
                      FormatValue(ParamValue(name->s))),
          "use letters, digits, '_', '-' and '.' only");
    }
    if (const char* use = run_folder::ReservedName(name->s)) {
      throw ConfigError(
          name->where, key + ".name",
          fmt::format("variant name \"{}\" is taken: {}", name->s, use),
          "choose another name (a variant's trials go into a folder of its "
          "name)");
    }
    if (auto it = seen.find(name->s); it != seen.end()) {
      throw ConfigError(
          name->where, key + ".name",
          fmt::format("duplicate variant name \"{}\"", name->s),
          fmt::format("variant names must be unique; the first is at {}",
                      it->second.ToString()));
    }
    seen[name->s] = name->where;
    Variant v;
    v.name = name->s;
    v.where = name->where;
    v.overlay = item;
    Remove(v.overlay, "name");
    for (const Node& m : v.overlay.members) {
      const std::string full = key + "." + m.key;
      if (m.key == "extends" || m.key == "sweep" || m.key == "variant") {
        throw ConfigError(
            m.key_where, full,
            fmt::format("`{}` cannot appear inside a variant", m.key),
            "variants change experiment, env, encoder and agent only");
      }
      if (!Contains(kVariantKeys, m.key)) {
        throw ConfigError(
            m.key_where, full,
            fmt::format("unknown key `{}` in variant \"{}\"", m.key, v.name),
            SuggestHint(m.key, kVariantKeys));
      }
      if (m.key == "experiment" && m.IsTable()) {
        for (const Node& e : m.members) {
          if (e.key == "name" || e.key == "output") {
            throw ConfigError(
                e.key_where, full + "." + e.key,
                fmt::format("a variant cannot change `experiment.{}`", e.key),
                "it applies to the whole experiment; each variant gets its "
                "own folder inside the output folder");
          }
        }
      }
    }
    out.push_back(std::move(v));
  }
  return out;
}

// --- sweeps
// -----------------------------------------------------------------------

struct SweepAxis {
  std::string key;   // "env.platform_radius"
  std::string full;  // sweep."env.platform_radius", for messages
  std::vector<std::string> path;
  SourceLocation key_where;
  std::vector<Node> nodes;
  std::vector<ParamValue> values;
};

// The running hash `h` with the next value `v`.
uint64_t Mix(uint64_t h, uint64_t v) { return Mix64(h ^ Mix64(v)); }

// A hash of `value` that agrees with ParamValue's ==: 0.0 and -0.0 hash
// alike. False for a value holding a NaN, which equals no value.
bool HashValue(const ParamValue& value, uint64_t& out) {
  auto number = [](double d, uint64_t& h) {
    if (std::isnan(d)) return false;
    if (d == 0.0) d = 0.0;
    uint64_t bits = 0;
    std::memcpy(&bits, &d, sizeof bits);
    h = Mix(h, bits);
    return true;
  };
  auto text = [](const std::string& s, uint64_t& h) {
    h = Mix(h, std::hash<std::string>{}(s));
  };
  uint64_t h = Mix(0, value.index());
  if (const auto* i = std::get_if<int64_t>(&value)) {
    h = Mix(h, static_cast<uint64_t>(*i));
  } else if (const auto* d = std::get_if<double>(&value)) {
    if (!number(*d, h)) return false;
  } else if (const auto* b = std::get_if<bool>(&value)) {
    h = Mix(h, *b ? 1 : 0);
  } else if (const auto* str = std::get_if<std::string>(&value)) {
    text(*str, h);
  } else if (const auto* vi = std::get_if<std::vector<int64_t>>(&value)) {
    for (int64_t x : *vi) h = Mix(h, static_cast<uint64_t>(x));
  } else if (const auto* vd = std::get_if<std::vector<double>>(&value)) {
    for (double x : *vd) {
      if (!number(x, h)) return false;
    }
  } else if (const auto* vs = std::get_if<std::vector<std::string>>(&value)) {
    for (const std::string& x : *vs) text(x, h);
  }
  out = h;
  return true;
}

std::vector<SweepAxis> ParseSweep(const Node* sweep) {
  std::vector<SweepAxis> out;
  if (!sweep) return out;
  if (!sweep->IsTable()) {
    TypeError(*sweep, "sweep", "a table",
              "[sweep] \"env.platform_radius\" = [0.5, 0.75]");
  }
  const std::vector<std::string> sections = {"experiment", "env", "agent",
                                             "encoder"};
  for (const Node& m : sweep->members) {
    SweepAxis axis;
    axis.key = m.key;
    axis.full = fmt::format("sweep.\"{}\"", m.key);
    axis.key_where = m.key_where;
    const std::string example = fmt::format(
        "\"{}\" = [0.5, 0.75]",
        m.key.find('.') == std::string::npos ? "env.platform_radius" : m.key);
    size_t start = 0;
    while (true) {
      const size_t dot = m.key.find('.', start);
      axis.path.push_back(m.key.substr(start, dot - start));
      if (dot == std::string::npos) break;
      start = dot + 1;
    }
    auto bad_key = [&](const std::string& why, const std::string& hint) {
      return ConfigError(m.key_where, axis.full,
                         fmt::format("sweep key `{}` {}", m.key, why), hint);
    };
    if (std::any_of(axis.path.begin(), axis.path.end(),
                    [](const std::string& s) { return s.empty(); })) {
      throw bad_key("has an empty part",
                    "sweep keys are dotted: section.key, e.g. " + example);
    }
    const std::string& section = axis.path[0];
    if (axis.path.size() == 1) {
      std::string hint = "sweep keys are dotted: section.key, e.g. " + example;
      if (Contains(kExperimentKeys, section)) {
        hint = fmt::format("did you mean `experiment.{}`?", section);
      }
      throw bad_key("names no section", hint);
    }
    if (!Contains(sections, section)) {
      if (Contains(kTopKeys, section)) {
        throw bad_key(fmt::format("cannot sweep over [{}]", section),
                      "sweeps vary experiment, env, encoder and agent values");
      }
      throw bad_key(fmt::format("addresses unknown section `{}`", section),
                    SuggestHint(section, sections));
    }
    const size_t want = section == "encoder" && axis.path.size() == 3 ? 3 : 2;
    if (axis.path.size() != want) {
      throw bad_key(
          "has too many parts",
          section == "encoder"
              ? "use encoder.<param> for one [encoder], "
                "encoder.<index>.<param> for an [[encoder]] chain"
              : "plugin parameters are flat: section.param, e.g. " + example);
    }
    if (want == 3) {
      size_t index = 0;
      if (!ParseIndex(axis.path[1], index)) {
        throw bad_key(
            fmt::format("has `{}` where a chain index belongs", axis.path[1]),
            "use encoder.<index>.<param>, e.g. encoder.0.noise");
      }
    }
    if (section == "experiment") {
      const std::string& name = axis.path[1];
      if (!Contains(kExperimentKeys, name)) {
        throw bad_key(
            fmt::format("addresses unknown key `{}` in [experiment]", name),
            SuggestHint(name, kExperimentKeys));
      }
      if (name != "episodes" && name != "trajectory_every") {
        throw bad_key(
            fmt::format("cannot vary `experiment.{}`", name),
            name == "seeds"
                ? "every sweep point already runs every seed in "
                  "experiment.seeds"
                : "only experiment.episodes and experiment.trajectory_every "
                  "can be swept");
      }
    }
    if (!m.IsArray()) {
      throw ConfigError(
          m.where, axis.full,
          fmt::format("sweep values must be an array, got {}", Describe(m)),
          "list the values to try, e.g. " + example);
    }
    if (m.items.empty()) {
      throw ConfigError(m.where, axis.full,
                        fmt::format("sweep over `{}` has no values", m.key),
                        "list the values to try, e.g. " + example);
    }
    axis.values.reserve(m.items.size());
    axis.nodes.reserve(m.items.size());
    // Repeats, found by sorting hashes of the values: n log n (a NaN equals
    // nothing, not even itself, so it is never a repeat; its trial ids
    // still must differ).
    std::vector<std::pair<uint64_t, size_t>> hashes;
    hashes.reserve(m.items.size());
    for (const Node& item : m.items) {
      ParamValue value = ToParamValue(item, m.key);
      uint64_t hash = 0;
      if (HashValue(value, hash)) hashes.emplace_back(hash, axis.values.size());
      axis.values.push_back(std::move(value));
      axis.nodes.push_back(item);
    }
    std::sort(hashes.begin(), hashes.end());
    // the first value (in file order) that repeats an earlier one: in each
    // run of equal hashes (in file order), the first that equals one before
    // it in the run
    size_t repeat = axis.values.size();
    for (size_t run = 0, end = 0; run < hashes.size(); run = end) {
      while (end < hashes.size() && hashes[end].first == hashes[run].first) {
        ++end;
      }
      bool found = false;
      for (size_t b = run + 1; b < end && !found; ++b) {
        for (size_t a = run; a < b && !found; ++a) {
          if (axis.values[hashes[a].second] == axis.values[hashes[b].second]) {
            repeat = std::min(repeat, hashes[b].second);
            found = true;
          }
        }
      }
    }
    if (repeat < axis.values.size()) {
      throw ConfigError(
          m.items[repeat].where, axis.full,
          fmt::format("sweep over `{}` lists {} twice", m.key,
                      Abbreviate(FormatValue(axis.values[repeat]))),
          "each value makes one sweep point; list it once");
    }
    out.push_back(std::move(axis));
  }
  return out;
}

// The table a sweep key addresses must exist in `doc` (the document of one
// variant).
void CheckSweepTarget(const Node& doc, const SweepAxis& axis) {
  const std::string& section = axis.path[0];
  if (section == "experiment") return;
  const Node* table = Find(doc, section);
  if (!table) {
    throw ConfigError(
        axis.key_where, axis.full,
        fmt::format("sweep key `{}` addresses [{}], which the experiment does "
                    "not define",
                    axis.key, section),
        fmt::format("add a [{}] table with a `plugin`", section));
  }
  if (section != "encoder") return;
  if (table->IsTable() && axis.path.size() == 3) {
    throw ConfigError(axis.key_where, axis.full,
                      fmt::format("sweep key `{}` indexes a chain, but "
                                  "[encoder] is a single table",
                                  axis.key),
                      fmt::format("use encoder.{}", axis.path[2]));
  }
  if (table->IsArray()) {
    if (axis.path.size() == 2) {
      throw ConfigError(
          axis.key_where, axis.full,
          fmt::format("sweep key `{}` does not say which encoder of the "
                      "chain it means",
                      axis.key),
          fmt::format("use encoder.<index>.{} (from 0)", axis.path[1]));
    }
    size_t index = 0;
    ParseIndex(axis.path[1], index);
    if (index >= table->items.size()) {
      throw ConfigError(axis.key_where, axis.full,
                        fmt::format("sweep key `{}`: the encoder chain has no "
                                    "element {}",
                                    axis.key, index),
                        fmt::format("the chain has {} element(s), numbered "
                                    "from 0",
                                    table->items.size()));
    }
  }
}

// The value in a folder name: strings unquoted, arrays without spaces.
std::string LabelValue(const ParamValue& value) {
  auto join = [](const auto& items, auto format) {
    std::string out = "[";
    for (size_t k = 0; k < items.size(); ++k) {
      if (k) out += ",";
      out += format(items[k]);
    }
    return out + "]";
  };
  if (const auto* s = std::get_if<std::string>(&value)) return *s;
  if (const auto* v = std::get_if<std::vector<std::string>>(&value)) {
    return join(*v, [](const std::string& x) { return x; });
  }
  if (const auto* v = std::get_if<std::vector<int64_t>>(&value)) {
    return join(*v, [](int64_t x) { return FormatValue(ParamValue(x)); });
  }
  if (const auto* v = std::get_if<std::vector<double>>(&value)) {
    return join(*v, [](double x) { return FormatValue(ParamValue(x)); });
  }
  return FormatValue(value);
}

// One path component: characters outside [A-Za-z0-9_.,=+[]-] become '_';
// over-long names are cut and made unique with a hash of the full text.
std::string SafeComponent(const std::string& text) {
  std::string out;
  for (char c : text) {
    const bool ok = IsBareKeyChar(c) || c == '.' || c == ',' || c == '=' ||
                    c == '+' || c == '[' || c == ']';
    out += ok ? c : '_';
  }
  if (out.size() > 200) {
    uint64_t hash = 1469598103934665603ULL;  // FNV-1a
    for (char c : text) {
      hash ^= static_cast<unsigned char>(c);
      hash *= 1099511628211ULL;
    }
    out = out.substr(0, 180) + fmt::format("~{:016x}", hash);
  }
  return out;
}

ConfigError WithContext(const ConfigError& e, const std::string& context) {
  if (context.empty()) return e;
  return ConfigError(e.where(), e.key(), e.message() + " (" + context + ")",
                     e.hint());
}

constexpr size_t kMaxTrials = 1000000;

}  // namespace

Experiment LoadExperiment(const std::filesystem::path& file,
                          const std::vector<std::string>& overrides,
                          bool expand) {
  std::vector<Override> sets;
  for (const std::string& arg : overrides) {
    sets.push_back(ParseOverride(arg));
    if (sets.back().path[0] == "extends") {
      throw ConfigError(sets.back().where, "extends",
                        "`extends` cannot be set from the command line",
                        "write a small file that extends this one instead");
    }
  }

  Node doc;
  {
    FileLoader loader;
    doc = std::move(LoadTree(file, loader, nullptr));
  }
  ApplyOverrides(doc, sets);

  const SourceLocation file_where{file.string(), 0, 0};
  const Node* variant_list = Find(doc, "variant");
  const bool has_variants =
      variant_list && !(variant_list->IsArray() && variant_list->items.empty());
  Parts base = Extract(doc, file_where, !has_variants);
  const std::vector<Variant> variants = ParseVariants(variant_list);
  const std::vector<SweepAxis> axes = ParseSweep(Find(doc, "sweep"));

  for (const Override& o : sets) {
    for (const SweepAxis& axis : axes) {
      const size_t n = std::min(o.path.size(), axis.path.size());
      if (std::equal(o.path.begin(),
                     o.path.begin() + static_cast<std::ptrdiff_t>(n),
                     axis.path.begin())) {
        throw ConfigError(
            o.where, o.key,
            fmt::format("`{}` is swept in [sweep]; --set cannot also set it",
                        axis.key),
            fmt::format("override the sweep instead: --set "
                        "'sweep.\"{}\"=[...]'",
                        axis.key));
      }
    }
  }

  Experiment out;
  out.file = file;
  out.settings = std::move(base.settings);
  out.merged_toml = Serialise(doc);
  for (const Variant& v : variants) out.variants.push_back(v.name);
  if (const Node* experiment = Find(doc, "experiment")) {
    if (const Node* output = Find(*experiment, "output")) {
      out.output_where = output->where;
    }
  }

  size_t points = 1;
  for (const SweepAxis& axis : axes) {
    points *= axis.values.size();
    if (points > kMaxTrials) break;
  }
  if (points > kMaxTrials) {
    throw ConfigError(
        axes.front().key_where, "sweep",
        fmt::format("the sweep has more than {} points", kMaxTrials),
        "sweep fewer keys or fewer values");
  }

  // What every variant and sweep point starts from: the document without
  // [sweep], [[variant]] and [arena], which Extract does not read (ParseSweep
  // and ParseVariants have copied what they need), so that the copies below
  // do not grow with the number of sweep values or variants.
  Node common;
  for (Node& m : doc.members) {
    if (m.key != "sweep" && m.key != "variant" && m.key != "arena") {
      common.members.push_back(std::move(m));
    }
  }
  doc = Node{};

  // Trial ids are "<prefix>seed_<seed>" and seeds are unique within a group,
  // so two trials share a folder exactly when two groups share a prefix.
  std::unordered_set<std::string> prefixes;
  const size_t passes = variants.empty() ? 1 : variants.size();
  for (size_t vi = 0; vi < passes; ++vi) {
    const Variant* variant = variants.empty() ? nullptr : &variants[vi];
    const std::string vcontext =
        variant ? fmt::format("variant \"{}\"", variant->name) : "";
    Node owned;
    try {
      if (variant) {
        owned = MergedCopy(common, variant->overlay, "");
        ApplyOverrides(owned, sets);  // --set wins over the variant
      }
      for (const SweepAxis& axis : axes) {
        CheckSweepTarget(variant ? owned : common, axis);
      }
    } catch (const ConfigError& e) {
      throw WithContext(e, vcontext);
    }
    const Node& vdoc = variant ? owned : common;
    // The trials of this variant, counted before any is made (seeds cannot
    // be swept): an experiment over the limit is refused at once.
    size_t seeds = 1;
    if (const Node* experiment = Find(vdoc, "experiment")) {
      const Node* list = experiment->IsTable() ? Find(*experiment, "seeds")
                                               : nullptr;
      if (list && list->IsArray() && !list->items.empty()) {
        seeds = list->items.size();
      }
    }
    if (out.trial_count + points * seeds > kMaxTrials) {
      throw ConfigError(
          file_where, "",
          fmt::format("the experiment has more than {} trials", kMaxTrials),
          "sweep fewer values, or use fewer seeds or variants");
    }
    std::vector<size_t> index(axes.size(), 0);
    for (size_t p = 0; p < points; ++p) {
      // Odometer: the last key varies fastest.
      size_t rest = p;
      for (size_t a = axes.size(); a-- > 0;) {
        index[a] = rest % axes[a].values.size();
        rest /= axes[a].values.size();
      }
      TrialGroup group;
      TrialConfig& trial = group.first;
      trial.variant = variant ? variant->name : "";
      if (variant) group.variant_where = variant->where;
      std::vector<std::string> label;
      // The sweep point's values as one overlay. --set was applied to the
      // variant's document already: it cannot touch a swept key, so
      // applying it again after the sweep point would change nothing.
      Node point_overlay;
      for (size_t a = 0; a < axes.size(); ++a) {
        const SweepAxis& axis = axes[a];
        trial.sweep_point.emplace_back(axis.key, axis.values[index[a]]);
        label.push_back(axis.key + "=" + LabelValue(axis.values[index[a]]));
        Merge(point_overlay,
              OverlayFor(axis.path, axis.nodes[index[a]], axis.key_where), "");
      }
      const std::string point = Join(label, ",");
      Parts parts;
      try {
        parts = axes.empty() ? Extract(vdoc, file_where, true)
                             : Extract(MergedCopy(vdoc, point_overlay, ""),
                                       file_where, true);
      } catch (const ConfigError& e) {
        std::string context = vcontext;
        if (!point.empty()) {
          context += (context.empty() ? "" : ", ") + ("sweep point " + point);
        }
        throw WithContext(e, context);
      }
      if (out.trial_count + parts.settings.seeds.size() > kMaxTrials) {
        throw ConfigError(
            file_where, "",
            fmt::format("the experiment has more than {} trials", kMaxTrials),
            "sweep fewer values, or use fewer seeds or variants");
      }
      if (variant) group.id_prefix = variant->name + "/";
      if (!axes.empty()) group.id_prefix += SafeComponent(point) + "/";
      // The seeds move into the group: a trial holds its own seed only, so
      // that the trial list grows linearly with the seeds.
      group.seeds = std::move(parts.settings.seeds);
      trial.seed = group.seeds.front();
      trial.id = group.Id(0);
      trial.experiment = std::move(parts.settings);
      trial.experiment.seeds = {trial.seed};
      trial.env = std::move(parts.env);
      trial.encoders = std::move(parts.encoders);
      trial.agent = std::move(parts.agent);
      trial.phases = std::move(parts.phases);
      if (!prefixes.insert(group.id_prefix).second) {
        throw ConfigError(
            axes.empty() ? file_where : axes.front().key_where, "sweep",
            fmt::format("two trials would share the folder `{}`", trial.id),
            "sweep values that differ only in characters unsafe in file "
            "names map to the same folder; make them distinct");
      }
      out.trial_count += group.size();
      if (expand) {
        for (size_t k = 0; k < group.size(); ++k) {
          out.trials.push_back(group.Trial(k));
        }
      }
      out.groups.push_back(std::move(group));
    }
  }
  return out;
}

TrialConfig TrialGroup::Trial(size_t k) const {
  TrialConfig t = first;
  t.seed = seeds.at(k);
  t.id = Id(k);
  t.experiment.seeds = {t.seed};
  return t;
}

std::string TrialGroup::Id(size_t k) const {
  return id_prefix + fmt::format("seed_{}", seeds.at(k));
}

std::map<std::string, UserValue> ParseParamOverrides(
    const std::vector<std::string>& overrides) {
  std::map<std::string, UserValue> out;
  for (const std::string& arg : overrides) {
    Override o = ParseOverride(arg);
    if (o.path.size() != 1) {
      throw ConfigError(o.where, o.key,
                        fmt::format("`{}` is not a parameter name", o.key),
                        "here --set names one parameter of the plugin, "
                        "without a section, e.g. --set radius=12");
    }
    out[o.key] = UserValue{ToParamValue(o.value, o.key), o.where};
  }
  return out;
}

}  // namespace navlab
