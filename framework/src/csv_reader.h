// Reading the CSV files navlab writes (trials.csv, episodes.csv,
// trajectories.csv), for the commands that read a run folder back: the
// export (track_export.h) and the run summary (run_summary.h).
#ifndef NAVLAB_SRC_CSV_READER_H_
#define NAVLAB_SRC_CSV_READER_H_

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "navlab/error.h"
#include "navlab/export.h"

namespace navlab {

// RFC 4180 records, read one at a time so that a long trajectories.csv is
// streamed. Quoted fields may hold commas, quotes ("") and line breaks.
class NAVLAB_API CsvReader {
 public:
  // Throws Error naming the file when it cannot be opened.
  explicit CsvReader(std::filesystem::path path);

  // The next record into `fields`; false at the end of the file. A blank
  // line is a record with one empty field. Throws ConfigError at an
  // unclosed quote.
  bool Next(std::vector<std::string>& fields);

  const std::filesystem::path& path() const { return path_; }
  // The line the last record started on.
  SourceLocation Where() const { return {path_.string(), line_, 0}; }

 private:
  std::filesystem::path path_;
  std::ifstream in_;
  int line_ = 0;
  int next_line_ = 1;
};

// A record of one empty field: a blank line.
inline bool IsBlankRecord(const std::vector<std::string>& fields) {
  return fields.size() == 1 && fields[0].empty();
}

// A CSV file's header, for columns looked up by name. `hint` ends the
// messages about a missing header or column.
class NAVLAB_API CsvColumns {
 public:
  CsvColumns(CsvReader& reader, std::string hint);

  std::optional<size_t> Find(std::string_view name) const;
  // Throws ConfigError naming the file and the column when it is missing.
  size_t Require(std::string_view name) const;
  // Checks that a record has one field per column (ConfigError at its line).
  void Check(const CsvReader& reader,
             const std::vector<std::string>& fields) const;
  const std::vector<std::string>& names() const { return names_; }

 private:
  std::string file_;
  std::string hint_;
  std::vector<std::string> names_;
};

// A field as a finite number / an integer; ConfigError at the record's line
// naming `column` otherwise.
NAVLAB_API double CsvDouble(const std::string& text, const CsvReader& reader,
                            std::string_view column);
NAVLAB_API int64_t CsvInt(const std::string& text, const CsvReader& reader,
                          std::string_view column);

// A row of trials.csv.
struct TrialRow {
  std::string id, variant, seed, env, agent, path;
  std::vector<std::string> sweep;  // values, in trials.csv's column order
};

struct TrialsCsv {
  std::vector<std::string> sweep_keys;  // the columns between variant and seed
  std::vector<TrialRow> rows;
};

// Reads a run folder's trials.csv. Throws ConfigError at a malformed row, a
// trial listed twice or a path outside the run folder.
NAVLAB_API TrialsCsv ReadTrialsCsv(const std::filesystem::path& file);

}  // namespace navlab

#endif  // NAVLAB_SRC_CSV_READER_H_
