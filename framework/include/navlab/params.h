// Parameter specifications and resolved parameter sets.
//
// Every plugin declares its parameters as a list of ParamSpec: name, type,
// default, unit, allowed range or choices and a one-line doc. The framework
// validates user values against that list (unknown names, wrong types, values
// out of range are errors naming the plugin and parameter) and hands the
// plugin's factory a ParamSet holding every parameter, defaults included.
#ifndef NAVLAB_PARAMS_H_
#define NAVLAB_PARAMS_H_

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <variant>
#include <vector>

#include "navlab/error.h"
#include "navlab/export.h"

namespace navlab {

enum class ParamType {
  kInt,
  kFloat,
  kBool,
  kString,
  kIntArray,
  kFloatArray,
  kStringArray,
};

// "int", "float", "bool", "string", "int[]", "float[]", "string[]".
NAVLAB_API const char* ParamTypeName(ParamType type);

// A parameter value. Integers are int64_t and reals double, as in TOML.
using ParamValue =
    std::variant<int64_t, double, bool, std::string, std::vector<int64_t>,
                 std::vector<double>, std::vector<std::string>>;

// The type a value holds.
NAVLAB_API ParamType TypeOf(const ParamValue& value);

// The value written as TOML: 3, 0.75, true, "paper-code", [1.0, 2.0].
NAVLAB_API std::string FormatValue(const ParamValue& value);

// One declared parameter. Build with the helpers below (IntParam, ...), which
// read like the table `navlab describe` prints.
struct NAVLAB_API ParamSpec {
  std::string name;
  ParamType type = ParamType::kFloat;
  ParamValue default_value = 0.0;
  // Physical unit ("pool units", "rad", "steps") or "" when dimensionless.
  std::string unit;
  // One line: what the parameter does, in a full sentence.
  std::string doc;
  // Inclusive bounds, for numbers and for every element of numeric arrays.
  std::optional<double> min;
  std::optional<double> max;
  // Allowed values of a string parameter (empty: any string).
  std::vector<std::string> choices;
  // Allowed lengths of an array parameter (empty: any length).
  std::vector<int> lengths;
  // The value may change between the protocol phases of a trial ([[phase]]
  // agent.<name> = ...; see Agent::Reconfigure and Environment rebuilds).
  // Environment parameters are always per-phase; for agents only those
  // marked here are.
  bool per_phase = false;

  // Builder-style setters: FloatParam("radius", 10.0).Unit("pool units")...
  ParamSpec& Unit(std::string u) { unit = std::move(u); return *this; }
  ParamSpec& Doc(std::string d) { doc = std::move(d); return *this; }
  ParamSpec& Min(double v) { min = v; return *this; }
  ParamSpec& Max(double v) { max = v; return *this; }
  ParamSpec& Range(double lo, double hi) { min = lo; max = hi; return *this; }
  ParamSpec& Choices(std::vector<std::string> c) {
    choices = std::move(c);
    return *this;
  }
  ParamSpec& Lengths(std::vector<int> l) { lengths = std::move(l); return *this; }
  ParamSpec& PerPhase() { per_phase = true; return *this; }

  // "[0, 10]", "> 0" ... or "" when unconstrained; as `describe` prints it.
  std::string RangeString() const;
};

NAVLAB_API ParamSpec IntParam(std::string name, int64_t default_value);
NAVLAB_API ParamSpec FloatParam(std::string name, double default_value);
NAVLAB_API ParamSpec BoolParam(std::string name, bool default_value);
NAVLAB_API ParamSpec StringParam(std::string name, std::string default_value);
NAVLAB_API ParamSpec IntArrayParam(std::string name,
                                   std::vector<int64_t> default_value);
NAVLAB_API ParamSpec FloatArrayParam(std::string name,
                                     std::vector<double> default_value);
NAVLAB_API ParamSpec StringArrayParam(std::string name,
                                      std::vector<std::string> default_value);

// A named bundle of parameter values applied over the defaults when the user
// sets the plugin's `preset` parameter; explicit user values override it.
struct NAVLAB_API Preset {
  std::string name;
  std::string doc;
  std::map<std::string, ParamValue> values;
};

// A user-supplied value and where it came from (for error messages).
struct NAVLAB_API UserValue {
  ParamValue value;
  SourceLocation where;
};

// The resolved parameters of one plugin instance: every declared parameter
// with its final value. Getters throw ConfigError naming the plugin and the
// parameter when the name is not declared or the type differs.
class NAVLAB_API ParamSet {
 public:
  ParamSet() = default;
  explicit ParamSet(std::string owner) : owner_(std::move(owner)) {}

  int64_t GetInt(const std::string& name) const;
  double GetFloat(const std::string& name) const;  // ints are widened
  bool GetBool(const std::string& name) const;
  const std::string& GetString(const std::string& name) const;
  const std::vector<int64_t>& GetIntArray(const std::string& name) const;
  std::vector<double> GetFloatArray(const std::string& name) const;
  const std::vector<std::string>& GetStringArray(const std::string& name) const;

  bool Has(const std::string& name) const { return values_.count(name) > 0; }
  const ParamValue& Get(const std::string& name) const;
  void Set(const std::string& name, ParamValue value) {
    values_[name] = std::move(value);
  }
  // Where a value came from: a file location, or unknown for defaults.
  SourceLocation Where(const std::string& name) const;
  void SetWhere(const std::string& name, SourceLocation where) {
    where_[name] = std::move(where);
  }

  // The plugin these parameters belong to, for messages ("circular_mwm").
  const std::string& owner() const { return owner_; }
  const std::map<std::string, ParamValue>& values() const { return values_; }

  // A ConfigError about parameter `name`, located where its value came from.
  // Plugins use it for checks that involve several parameters:
  //   throw params.Invalid("platform_distance", "exceeds the pool radius");
  ConfigError Invalid(const std::string& name, const std::string& message,
                      const std::string& hint = "") const;

 private:
  std::string owner_;
  std::map<std::string, ParamValue> values_;
  std::map<std::string, SourceLocation> where_;
};

// Checks the user values against the specs and returns the resolved set:
// defaults, then the preset named by a `preset` parameter (if declared and
// set), then the user values. Unknown names get a "did you mean" hint; ints
// are accepted for floats; every value is checked against range, choices and
// array lengths. `owner` names the plugin in messages.
NAVLAB_API ParamSet ResolveParams(const std::string& owner,
                                  const std::vector<ParamSpec>& specs,
                                  const std::vector<Preset>& presets,
                                  const std::map<std::string, UserValue>& user);

// The candidate closest to `name` by edit distance, or "" if none is close
// enough to be a plausible typo.
NAVLAB_API std::string NearestName(const std::string& name,
                                   const std::vector<std::string>& candidates);

}  // namespace navlab

#endif  // NAVLAB_PARAMS_H_
