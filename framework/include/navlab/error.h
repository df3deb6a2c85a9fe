// Error types shared by the host, the framework and every plugin.
//
// Every error a user can cause carries enough context to be fixed without
// reading the source: the file, line and column of a configuration value, or
// the plugin and parameter it concerns, plus a hint. The host maps the kind of
// error to the process exit code (see ExitCode()).
#ifndef NAVLAB_ERROR_H_
#define NAVLAB_ERROR_H_

#include <stdexcept>
#include <string>

#include "navlab/export.h"

namespace navlab {

// Where a configuration value came from. `file` is empty when the value has no
// source (a built-in default); `line` and `column` are 1-based, 0 if unknown.
struct NAVLAB_API SourceLocation {
  std::string file;
  int line = 0;
  int column = 0;

  bool Known() const { return !file.empty(); }
  // "file:line:column", "file" or "" depending on what is known.
  std::string ToString() const;
};

// Base class of every navlab error. what() is the complete, formatted message.
class NAVLAB_API Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
  // Defined in libnavlab, not inline: an exception thrown by a plugin must
  // not need code from the plugin's library to be destroyed, since the
  // library may be unloaded while the exception propagates.
  ~Error() override;
  // Process exit code for this error: 2 for bad user input, 1 otherwise.
  virtual int ExitCode() const { return 1; }
};

// Bad user input: a configuration file, a command-line value or a parameter.
// The message is formatted as "LOCATION: error: MESSAGE\n  hint: HINT".
class NAVLAB_API ConfigError : public Error {
 public:
  ConfigError(SourceLocation where, std::string key, std::string message,
              std::string hint = "");
  ~ConfigError() override;
  int ExitCode() const override { return 2; }

  const SourceLocation& where() const { return where_; }
  const std::string& key() const { return key_; }
  const std::string& message() const { return message_; }
  const std::string& hint() const { return hint_; }

 private:
  SourceLocation where_;
  std::string key_;
  std::string message_;
  std::string hint_;
};

// A plugin could not be loaded, or one of its factories or methods failed.
class NAVLAB_API PluginError : public Error {
 public:
  using Error::Error;
  ~PluginError() override;
};

// Bad input to a command (an unknown flag, a missing argument): exit code 2.
class NAVLAB_API UsageError : public Error {
 public:
  using Error::Error;
  ~UsageError() override;
  int ExitCode() const override { return 2; }
};

}  // namespace navlab

#endif  // NAVLAB_ERROR_H_
