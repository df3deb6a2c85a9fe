#include "navlab/params.h"

#include <fmt/format.h>

#include <algorithm>
#include <cmath>
#include <limits>

namespace navlab {

const char* ParamTypeName(ParamType type) {
  switch (type) {
    case ParamType::kInt: return "int";
    case ParamType::kFloat: return "float";
    case ParamType::kBool: return "bool";
    case ParamType::kString: return "string";
    case ParamType::kIntArray: return "int[]";
    case ParamType::kFloatArray: return "float[]";
    case ParamType::kStringArray: return "string[]";
  }
  return "?";
}

ParamType TypeOf(const ParamValue& value) {
  return static_cast<ParamType>(value.index());
}

namespace {

// Shortest decimal that reads back to the same double, always with a '.' or
// exponent so TOML reads it as a float.
std::string FormatFloat(double v) {
  if (std::isnan(v)) return "nan";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  std::string s = fmt::format("{}", v);
  if (s.find_first_of(".eE") == std::string::npos) s += ".0";
  return s;
}

std::string Quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\t': out += "\\t"; break;
      default: out += c;
    }
  }
  return out + "\"";
}

template <typename T, typename F>
std::string FormatArray(const std::vector<T>& values, F format) {
  std::string out = "[";
  for (size_t i = 0; i < values.size(); ++i) {
    if (i) out += ", ";
    out += format(values[i]);
  }
  return out + "]";
}

}  // namespace

std::string FormatValue(const ParamValue& value) {
  switch (TypeOf(value)) {
    case ParamType::kInt: return fmt::format("{}", std::get<int64_t>(value));
    case ParamType::kFloat: return FormatFloat(std::get<double>(value));
    case ParamType::kBool: return std::get<bool>(value) ? "true" : "false";
    case ParamType::kString: return Quote(std::get<std::string>(value));
    case ParamType::kIntArray:
      return FormatArray(std::get<std::vector<int64_t>>(value),
                         [](int64_t v) { return fmt::format("{}", v); });
    case ParamType::kFloatArray:
      return FormatArray(std::get<std::vector<double>>(value), FormatFloat);
    case ParamType::kStringArray:
      return FormatArray(std::get<std::vector<std::string>>(value), Quote);
  }
  return "";
}

std::string ParamSpec::RangeString() const {
  if (!choices.empty()) {
    std::string out;
    for (size_t i = 0; i < choices.size(); ++i) {
      if (i) out += " | ";
      out += choices[i];
    }
    return out;
  }
  std::string out;
  if (min && max) {
    out = fmt::format("[{}, {}]", *min, *max);
  } else if (min) {
    out = fmt::format(">= {}", *min);
  } else if (max) {
    out = fmt::format("<= {}", *max);
  }
  if (!lengths.empty()) {
    std::string l;
    for (size_t i = 0; i < lengths.size(); ++i) {
      if (i) l += " or ";
      l += std::to_string(lengths[i]);
    }
    out += (out.empty() ? "" : ", ") + ("length " + l);
  }
  return out;
}

namespace {
ParamSpec MakeSpec(std::string name, ParamType type, ParamValue value) {
  ParamSpec s;
  s.name = std::move(name);
  s.type = type;
  s.default_value = std::move(value);
  return s;
}
}  // namespace

ParamSpec IntParam(std::string name, int64_t v) {
  return MakeSpec(std::move(name), ParamType::kInt, v);
}
ParamSpec FloatParam(std::string name, double v) {
  return MakeSpec(std::move(name), ParamType::kFloat, v);
}
ParamSpec BoolParam(std::string name, bool v) {
  return MakeSpec(std::move(name), ParamType::kBool, v);
}
ParamSpec StringParam(std::string name, std::string v) {
  return MakeSpec(std::move(name), ParamType::kString, std::move(v));
}
ParamSpec IntArrayParam(std::string name, std::vector<int64_t> v) {
  return MakeSpec(std::move(name), ParamType::kIntArray, std::move(v));
}
ParamSpec FloatArrayParam(std::string name, std::vector<double> v) {
  return MakeSpec(std::move(name), ParamType::kFloatArray, std::move(v));
}
ParamSpec StringArrayParam(std::string name, std::vector<std::string> v) {
  return MakeSpec(std::move(name), ParamType::kStringArray, std::move(v));
}

// --- ParamSet ---------------------------------------------------------------

const ParamValue& ParamSet::Get(const std::string& name) const {
  auto it = values_.find(name);
  if (it == values_.end()) {
    std::vector<std::string> names;
    for (const auto& [k, v] : values_) names.push_back(k);
    const std::string near = NearestName(name, names);
    throw ConfigError({}, name,
                      fmt::format("plugin `{}` has no parameter `{}`", owner_,
                                  name),
                      near.empty() ? "" : fmt::format("did you mean `{}`?", near));
  }
  return it->second;
}

namespace {
template <typename T>
const T& GetAs(const ParamSet& set, const std::string& name, ParamType want) {
  const ParamValue& v = set.Get(name);
  if (const T* p = std::get_if<T>(&v)) return *p;
  throw ConfigError(set.Where(name), name,
                    fmt::format("parameter `{}` of plugin `{}` is {}, read as {}",
                                name, set.owner(), ParamTypeName(TypeOf(v)),
                                ParamTypeName(want)));
}
}  // namespace

int64_t ParamSet::GetInt(const std::string& name) const {
  return GetAs<int64_t>(*this, name, ParamType::kInt);
}
double ParamSet::GetFloat(const std::string& name) const {
  const ParamValue& v = Get(name);
  if (const int64_t* i = std::get_if<int64_t>(&v)) return static_cast<double>(*i);
  return GetAs<double>(*this, name, ParamType::kFloat);
}
bool ParamSet::GetBool(const std::string& name) const {
  return GetAs<bool>(*this, name, ParamType::kBool);
}
const std::string& ParamSet::GetString(const std::string& name) const {
  return GetAs<std::string>(*this, name, ParamType::kString);
}
const std::vector<int64_t>& ParamSet::GetIntArray(const std::string& name) const {
  return GetAs<std::vector<int64_t>>(*this, name, ParamType::kIntArray);
}
std::vector<double> ParamSet::GetFloatArray(const std::string& name) const {
  const ParamValue& v = Get(name);
  if (const auto* i = std::get_if<std::vector<int64_t>>(&v)) {
    return std::vector<double>(i->begin(), i->end());
  }
  return GetAs<std::vector<double>>(*this, name, ParamType::kFloatArray);
}
const std::vector<std::string>& ParamSet::GetStringArray(
    const std::string& name) const {
  return GetAs<std::vector<std::string>>(*this, name, ParamType::kStringArray);
}

SourceLocation ParamSet::Where(const std::string& name) const {
  auto it = where_.find(name);
  return it == where_.end() ? SourceLocation{} : it->second;
}

ConfigError ParamSet::Invalid(const std::string& name,
                              const std::string& message,
                              const std::string& hint) const {
  return ConfigError(Where(name), name,
                     fmt::format("{}.{}: {}", owner_, name, message), hint);
}

// --- resolution ---------------------------------------------------------------

std::string NearestName(const std::string& name,
                        const std::vector<std::string>& candidates) {
  // Levenshtein distance; accept a candidate within a third of the name's
  // length (at least 2 edits), or one that contains / is contained in it.
  auto distance = [](const std::string& a, const std::string& b) {
    std::vector<size_t> row(b.size() + 1);
    for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
    for (size_t i = 1; i <= a.size(); ++i) {
      size_t diag = row[0];
      row[0] = i;
      for (size_t j = 1; j <= b.size(); ++j) {
        const size_t up = row[j];
        row[j] = std::min({row[j] + 1, row[j - 1] + 1,
                           diag + (a[i - 1] == b[j - 1] ? 0 : 1)});
        diag = up;
      }
    }
    return row[b.size()];
  };
  std::string best;
  size_t best_d = std::numeric_limits<size_t>::max();
  for (const auto& c : candidates) {
    const size_t d = distance(name, c);
    if (d < best_d) {
      best_d = d;
      best = c;
    }
  }
  if (best.empty()) return "";
  const size_t limit = std::max<size_t>(2, name.size() / 3);
  if (best_d <= limit) return best;
  for (const auto& c : candidates) {
    if (name.size() >= 3 && (c.find(name) != std::string::npos ||
                             name.find(c) != std::string::npos)) {
      return c;
    }
  }
  return "";
}

namespace {

// Converts `value` to the declared type where that is lossless (int -> float,
// int[] -> float[], empty array of any type); returns false otherwise.
bool Coerce(ParamType want, ParamValue& value) {
  const ParamType have = TypeOf(value);
  if (have == want) return true;
  if (want == ParamType::kFloat && have == ParamType::kInt) {
    value = static_cast<double>(std::get<int64_t>(value));
    return true;
  }
  if (want == ParamType::kFloatArray && have == ParamType::kIntArray) {
    const auto& ints = std::get<std::vector<int64_t>>(value);
    value = std::vector<double>(ints.begin(), ints.end());
    return true;
  }
  // An empty TOML array has no element type; accept it for any array.
  auto empty_array = [&] {
    switch (have) {
      case ParamType::kIntArray: return std::get<std::vector<int64_t>>(value).empty();
      case ParamType::kFloatArray: return std::get<std::vector<double>>(value).empty();
      case ParamType::kStringArray:
        return std::get<std::vector<std::string>>(value).empty();
      default: return false;
    }
  };
  if (empty_array()) {
    switch (want) {
      case ParamType::kIntArray: value = std::vector<int64_t>{}; return true;
      case ParamType::kFloatArray: value = std::vector<double>{}; return true;
      case ParamType::kStringArray: value = std::vector<std::string>{}; return true;
      default: return false;
    }
  }
  return false;
}

void CheckValue(const std::string& owner, const ParamSpec& spec,
                const ParamValue& value, const SourceLocation& where) {
  const std::string key = owner + "." + spec.name;
  auto check_number = [&](double v, const std::string& what) {
    if (!std::isfinite(v)) {
      throw ConfigError(where, spec.name,
                        fmt::format("{} = {}{} is not a finite number", key,
                                    FormatValue(value), what),
                        fmt::format("{}{}", spec.doc,
                                    spec.unit.empty() ? "" : " (in " + spec.unit + ")"));
    }
    if ((spec.min && v < *spec.min) ||
        (spec.max && v > *spec.max)) {
      throw ConfigError(
          where, spec.name,
          fmt::format("{} = {} is out of range {}{}", key, FormatValue(value),
                      spec.RangeString(), what),
          fmt::format("{}{}", spec.doc,
                      spec.unit.empty() ? "" : " (in " + spec.unit + ")"));
    }
  };
  switch (spec.type) {
    case ParamType::kInt:
      check_number(static_cast<double>(std::get<int64_t>(value)), "");
      break;
    case ParamType::kFloat:
      check_number(std::get<double>(value), "");
      break;
    case ParamType::kString:
      if (!spec.choices.empty() &&
          std::find(spec.choices.begin(), spec.choices.end(),
                    std::get<std::string>(value)) == spec.choices.end()) {
        const std::string near =
            NearestName(std::get<std::string>(value), spec.choices);
        throw ConfigError(
            where, spec.name,
            fmt::format("{} = {} is not one of: {}", key, FormatValue(value),
                        spec.RangeString()),
            near.empty() ? spec.doc : fmt::format("did you mean \"{}\"?", near));
      }
      break;
    default:
      break;
  }
  auto check_length = [&](size_t n) {
    if (!spec.lengths.empty() &&
        std::find(spec.lengths.begin(), spec.lengths.end(),
                  static_cast<int>(n)) == spec.lengths.end()) {
      throw ConfigError(where, spec.name,
                        fmt::format("{} has {} elements; allowed: {}", key, n,
                                    spec.RangeString()),
                        spec.doc);
    }
  };
  if (const auto* a = std::get_if<std::vector<int64_t>>(&value)) {
    check_length(a->size());
    for (size_t i = 0; i < a->size(); ++i) {
      check_number(static_cast<double>((*a)[i]),
                   fmt::format(" (element {})", i));
    }
  } else if (const auto* f = std::get_if<std::vector<double>>(&value)) {
    check_length(f->size());
    for (size_t i = 0; i < f->size(); ++i) {
      check_number((*f)[i], fmt::format(" (element {})", i));
    }
  } else if (const auto* s = std::get_if<std::vector<std::string>>(&value)) {
    check_length(s->size());
  }
}

}  // namespace

ParamSet ResolveParams(const std::string& owner,
                       const std::vector<ParamSpec>& specs,
                       const std::vector<Preset>& presets,
                       const std::map<std::string, UserValue>& user) {
  ParamSet out(owner);
  std::vector<std::string> names;
  for (const auto& spec : specs) {
    out.Set(spec.name, spec.default_value);
    names.push_back(spec.name);
  }
  auto find_spec = [&](const std::string& name) -> const ParamSpec* {
    for (const auto& spec : specs) {
      if (spec.name == name) return &spec;
    }
    return nullptr;
  };
  auto apply = [&](const std::string& name, ParamValue value,
                   const SourceLocation& where) {
    const ParamSpec* spec = find_spec(name);
    if (!spec) {
      const std::string near = NearestName(name, names);
      throw ConfigError(
          where, name,
          fmt::format("unknown parameter `{}` for plugin `{}`", name, owner),
          near.empty()
              ? fmt::format("`navlab describe {}` lists its parameters", owner)
              : fmt::format("did you mean `{}`?", near));
    }
    if (!Coerce(spec->type, value)) {
      throw ConfigError(
          where, name,
          fmt::format("{}.{} must be {}, got {} {}", owner, name,
                      ParamTypeName(spec->type), ParamTypeName(TypeOf(value)),
                      FormatValue(value)),
          fmt::format("{} (default {})", spec->doc,
                      FormatValue(spec->default_value)));
    }
    CheckValue(owner, *spec, value, where);
    out.Set(name, std::move(value));
    out.SetWhere(name, where);
  };

  // The preset first (the user's choice or the declared default), so that
  // explicit values override it.
  if (find_spec("preset")) {
    SourceLocation preset_where;
    if (auto it = user.find("preset"); it != user.end()) {
      apply("preset", it->second.value, it->second.where);
      preset_where = it->second.where;
    }
    const std::string& chosen = out.GetString("preset");
    const Preset* preset = nullptr;
    for (const auto& p : presets) {
      if (p.name == chosen) preset = &p;
    }
    if (preset) {
      for (const auto& [name, value] : preset->values) {
        apply(name, value, preset_where);
      }
    } else if (!chosen.empty() && chosen != "none") {
      std::vector<std::string> preset_names;
      for (const auto& p : presets) preset_names.push_back(p.name);
      const std::string near = NearestName(chosen, preset_names);
      throw ConfigError(preset_where, "preset",
                        fmt::format("plugin `{}` has no preset \"{}\"", owner,
                                    chosen),
                        near.empty() ? "" : fmt::format("did you mean \"{}\"?", near));
    }
  }
  for (const auto& [name, uv] : user) {
    if (name == "preset" && find_spec("preset")) continue;
    apply(name, uv.value, uv.where);
  }
  return out;
}

}  // namespace navlab
