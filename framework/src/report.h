// `navlab report`: the HTML report of a run folder, made by navlab's Python
// report package (framework/python/navlab_report/):
//
//   $NAVLAB_PYTHON -m navlab_report RUN_DIR --out TEMP --navlab <navlab>
//       --quiet [extra]
//
// with PYTHONPATH=<package folder>:$PYTHONPATH (--quiet: the package's
// message would name TEMP; navlab says where the report is).
//
// The package folder sits beside the plugins, relative to the executable:
// <prefix>/share/navlab/python, in the build tree (a link to the sources,
// made by the build) and after `cmake --install`. The interpreter is
// NAVLAB_PYTHON, else /usr/bin/python3 (Debian's, which sees Debian's
// python3-* packages). The package writes into TEMP, a new folder beside the
// output folder (RUN_DIR/report unless --out); when it succeeds navlab lists
// its files in TEMP/navlab_report.toml (run_folder.h) and renames TEMP over
// the output folder, whose previous report it deletes first (only the files
// that report's marker lists: anything else in the folder is refused before
// the package runs).
#ifndef NAVLAB_SRC_REPORT_H_
#define NAVLAB_SRC_REPORT_H_

#include <filesystem>
#include <ostream>
#include <string>
#include <vector>

#include "navlab/export.h"

namespace navlab {

// What to tell a user whose Python lacks the report's packages.
inline constexpr const char* kReportPackagesHint =
    "apt-get install python3-matplotlib python3-pandas python3-scipy "
    "(scripts/dev.sh run installs them), or NAVLAB_PYTHON=<a python3 that "
    "imports matplotlib, numpy, scipy and pandas>";

struct ReportOptions {
  std::filesystem::path run_dir;
  std::filesystem::path output;         // "": run_dir / "report"
  std::vector<std::string> extra_args;  // passed on to the package
  // Prepended to NAVLAB_PLUGIN_PATH for the package, so that navlab commands
  // it runs find the plugins this one was given with --plugin-path.
  std::vector<std::filesystem::path> plugin_dirs;
};

// The output folder of `options`.
NAVLAB_API std::filesystem::path ReportOutput(const ReportOptions& options);

// The folder that holds navlab_report/ (what PYTHONPATH gets). Throws
// UsageError (exit code 2) when the package is not there.
NAVLAB_API std::filesystem::path ReportPackageDir();

// The navlab executable the package is told about: this program when it is
// navlab, else (a test binary calling the command line in-process) the
// navlab beside it.
NAVLAB_API std::filesystem::path NavlabExecutable();

// Makes the report (see above); messages of the package go to `out` and
// `err` as it prints them. Returns the package's exit code (128 + the
// signal if one ended it). Throws UsageError (exit code 2) before anything
// is written when the run folder has no trials.csv, the output folder holds
// what navlab report did not write, the package is missing, or the
// interpreter is missing or cannot import matplotlib, numpy, scipy and
// pandas (with kReportPackagesHint).
NAVLAB_API int MakeReport(const ReportOptions& options, std::ostream& out,
                          std::ostream& err);

// The package's own --help after a heading, for `navlab report --help`;
// "" when it cannot be run.
NAVLAB_API std::string ReportPackageHelp();

}  // namespace navlab

#endif  // NAVLAB_SRC_REPORT_H_
