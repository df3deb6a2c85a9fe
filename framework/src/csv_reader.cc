#include "csv_reader.h"

#include <fmt/format.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <set>

namespace navlab {

namespace fs = std::filesystem;

CsvReader::CsvReader(fs::path path) : path_(std::move(path)) {
  in_.open(path_, std::ios::binary);
  if (!in_) {
    throw Error(fmt::format("cannot read {}", path_.string()));
  }
}

bool CsvReader::Next(std::vector<std::string>& fields) {
  std::streambuf& buf = *in_.rdbuf();
  fields.clear();
  int c = buf.sbumpc();
  if (c == EOF) return false;
  line_ = next_line_;
  std::string field;
  bool quoted = false;
  for (;; c = buf.sbumpc()) {
    if (quoted) {
      if (c == EOF) {
        throw ConfigError(Where(), "", "a quoted field is not closed");
      }
      if (c == '"') {
        if (buf.sgetc() == '"') {
          buf.sbumpc();
          field += '"';
        } else {
          quoted = false;
        }
      } else {
        if (c == '\n') ++next_line_;
        field += static_cast<char>(c);
      }
    } else if (c == EOF || c == '\n') {
      if (c == '\n') ++next_line_;
      fields.push_back(std::move(field));
      return true;
    } else if (c == ',') {
      fields.push_back(std::move(field));
      field.clear();
    } else if (c == '"' && field.empty()) {
      quoted = true;
    } else if (c != '\r' || buf.sgetc() != '\n') {
      field += static_cast<char>(c);
    }
  }
}

CsvColumns::CsvColumns(CsvReader& reader, std::string hint)
    : hint_(std::move(hint)) {
  if (!reader.Next(names_) || IsBlankRecord(names_)) {
    throw ConfigError({reader.path().string(), 1, 0}, "",
                      fmt::format("{} is empty: it has no header line",
                                  reader.path().string()),
                      hint_);
  }
  file_ = reader.path().string();
}

std::optional<size_t> CsvColumns::Find(std::string_view name) const {
  auto it = std::find(names_.begin(), names_.end(), name);
  if (it == names_.end()) return std::nullopt;
  return static_cast<size_t>(it - names_.begin());
}

size_t CsvColumns::Require(std::string_view name) const {
  if (auto i = Find(name)) return *i;
  throw ConfigError({file_, 1, 0}, std::string(name),
                    fmt::format("{} has no column `{}`", file_, name), hint_);
}

void CsvColumns::Check(const CsvReader& reader,
                       const std::vector<std::string>& fields) const {
  if (fields.size() != names_.size()) {
    throw ConfigError(reader.Where(), "",
                      fmt::format("{} fields, but the header has {}",
                                  fields.size(), names_.size()));
  }
}

double CsvDouble(const std::string& text, const CsvReader& reader,
                 std::string_view column) {
  double v = 0.0;
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (ec != std::errc() || ptr != end || text.empty() || !std::isfinite(v)) {
    throw ConfigError(
        reader.Where(), std::string(column),
        fmt::format("`{}` is \"{}\", not a finite number", column, text));
  }
  return v;
}

int64_t CsvInt(const std::string& text, const CsvReader& reader,
               std::string_view column) {
  int64_t v = 0;
  const char* end = text.data() + text.size();
  auto [ptr, ec] = std::from_chars(text.data(), end, v);
  if (ec != std::errc() || ptr != end || text.empty()) {
    throw ConfigError(
        reader.Where(), std::string(column),
        fmt::format("`{}` is \"{}\", not an integer", column, text));
  }
  return v;
}

TrialsCsv ReadTrialsCsv(const fs::path& file) {
  CsvReader reader(file);
  const CsvColumns columns(reader, "trials.csv is written by `navlab run`");
  const size_t trial = columns.Require("trial");
  const size_t variant = columns.Require("variant");
  const size_t seed = columns.Require("seed");
  const size_t env = columns.Require("env");
  const size_t agent = columns.Require("agent");
  const size_t path = columns.Require("path");
  TrialsCsv out;
  // The sweep keys are the columns between variant and seed.
  for (size_t i = variant + 1; i < seed; ++i) {
    out.sweep_keys.push_back(columns.names()[i]);
  }
  std::vector<std::string> f;
  std::set<std::string> ids;
  while (reader.Next(f)) {
    if (IsBlankRecord(f)) continue;
    columns.Check(reader, f);
    TrialRow row{f[trial], f[variant], f[seed], f[env], f[agent], f[path], {}};
    for (size_t i = variant + 1; i < seed; ++i) row.sweep.push_back(f[i]);
    const fs::path p(row.path);
    const bool escapes = std::any_of(
        p.begin(), p.end(), [](const fs::path& part) { return part == ".."; });
    if (row.id.empty() || p.is_absolute() || escapes ||
        p.filename() != "episodes.csv") {
      throw ConfigError(
          reader.Where(), "path",
          fmt::format("trial \"{}\" has path \"{}\"; expected "
                      "<trial id>/episodes.csv inside the run folder",
                      row.id, row.path));
    }
    if (!ids.insert(row.id).second) {
      throw ConfigError(reader.Where(), "trial",
                        fmt::format("trial \"{}\" is listed twice", row.id));
    }
    out.rows.push_back(std::move(row));
  }
  return out;
}

}  // namespace navlab
