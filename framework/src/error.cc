#include "navlab/error.h"

#include <fmt/format.h>

namespace navlab {

std::string SourceLocation::ToString() const {
  if (file.empty()) return "";
  if (line <= 0) return file;
  if (column <= 0) return fmt::format("{}:{}", file, line);
  return fmt::format("{}:{}:{}", file, line, column);
}

namespace {

std::string FormatConfigError(const SourceLocation& where,
                              const std::string& message,
                              const std::string& hint) {
  std::string out;
  if (where.Known()) out = where.ToString() + ": ";
  out += "error: " + message;
  if (!hint.empty()) out += "\n  hint: " + hint;
  return out;
}

}  // namespace

Error::~Error() = default;
ConfigError::~ConfigError() = default;
PluginError::~PluginError() = default;
UsageError::~UsageError() = default;

ConfigError::ConfigError(SourceLocation where, std::string key,
                         std::string message, std::string hint)
    : Error(FormatConfigError(where, message, hint)),
      where_(std::move(where)),
      key_(std::move(key)),
      message_(std::move(message)),
      hint_(std::move(hint)) {}

}  // namespace navlab
