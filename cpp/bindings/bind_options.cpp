// Options: parsed from the flat dict by the field tables (robust/options.hpp, estimators/filter_options.hpp), so
// that the known keys, their types, ranges and choices are written once. _NativeOptions exposes every field (read
// only, field by field) and _option_fields() the tables, which tests/test_options_table.py compares with the
// Python dataclass.
#include "options.hpp"

#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <cstdint>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

using namespace nefsac;

namespace {
template <class T>
constexpr const char* kind_name() {
  if constexpr (std::is_same_v<T, bool>) return "bool";
  else if constexpr (std::is_same_v<T, double>) return "float";
  else if constexpr (std::is_same_v<T, uint64_t>) return "uint64";
  else if constexpr (std::is_same_v<T, int64_t>) return "int64";
  else return "int";
}

nb::builtin_exception bad(const char* k, const std::string& what) {
  return nb::value_error((std::string("options.") + k + ": " + what).c_str());
}

// Visits both tables with v(name, part of NativeOptions, member, spec).
template <class V>
void visit_all(V&& v) {
  visit_option_fields([&](const char* name, auto member, const auto& spec) { v(name, &NativeOptions::ransac, member, spec); });
  visit_filter_option_fields([&](const char* name, auto member, const auto& spec) { v(name, &NativeOptions::filter, member, spec); });
}

std::vector<std::string> known_keys() {
  std::vector<std::string> keys;
  visit_all([&](const char* name, auto, auto, const auto&) { keys.emplace_back(name); });
  return keys;
}

// One value of the dict into its field: a value of the wrong type or out of the field's range is a ValueError
// naming the option (not std::bad_cast, not a silent truncation of e.g. 2**40 into an int field).
template <class T, class Spec>
void parse_value(const char* k, const nb::handle& h, const Spec& spec, T& out) {
  if constexpr (std::is_enum_v<T>) {
    std::string v;
    try { v = nb::cast<std::string>(h); } catch (const nb::cast_error&) { throw bad(k, "expected a string"); }
    for (size_t i = 0; i < std::size(spec.names); ++i)
      if (v == spec.names[i]) { out = T(i); return; }
    throw bad(k, "unknown value '" + v + "'");
  } else if constexpr (std::is_same_v<T, bool>) {
    try { out = nb::cast<bool>(h); } catch (const nb::cast_error&) { throw bad(k, "expected a bool"); }
  } else if constexpr (std::is_same_v<T, double>) {
    try { out = nb::cast<double>(h); } catch (const nb::cast_error&) { throw bad(k, "expected a number"); }
  } else if constexpr (std::is_same_v<T, uint64_t>) {
    try { out = nb::cast<uint64_t>(h); } catch (const nb::cast_error&) { throw bad(k, "expected an integer in [0, 2**64)"); }
  } else {
    int64_t x;
    try { x = nb::cast<int64_t>(h); } catch (const nb::cast_error&) { throw bad(k, "expected an integer within int64"); }
    if (x < int64_t(std::numeric_limits<T>::min()) || x > int64_t(std::numeric_limits<T>::max()))
      throw bad(k, "out of range of the native field");
    out = T(x);
  }
}

// The unknown-key error, with the nearest known names (Python's difflib).
[[noreturn]] void unknown_key(const std::string& k, const std::vector<std::string>& keys) {
  std::string msg = "unknown option '" + k + "'";
  try {
    nb::list near = nb::cast<nb::list>(nb::module_::import_("difflib").attr("get_close_matches")(k, keys, 3, 0.6));
    if (nb::len(near) > 0) {
      msg += "; did you mean";
      for (size_t i = 0; i < nb::len(near); ++i) msg += (i ? ", '" : " '") + nb::cast<std::string>(near[i]) + "'";
      msg += "?";
    }
  } catch (const nb::python_error&) {
  }
  throw nb::value_error(msg.c_str());
}

NativeOptions parse_options(const nb::dict& d) {
  static const std::vector<std::string> keys = known_keys();
  for (auto item : d) {
    std::string k;
    try { k = nb::cast<std::string>(item.first); } catch (const nb::cast_error&) { throw nb::value_error("options: keys must be option names (str)"); }
    bool ok = false;
    for (const std::string& kk : keys) ok |= (k == kk);
    if (!ok) unknown_key(k, keys);
  }
  NativeOptions o;
  visit_all([&](const char* name, auto part, auto member, const auto& spec) {
    if (d.contains(name)) parse_value(name, d[name], spec, (o.*part).*member);
  });
  std::string err = o.ransac.check();
  if (err.empty()) err = o.filter.check();
  if (!err.empty()) throw nb::value_error(("options." + err).c_str());
  return o;
}

// A field's value for Python: enums by name.
template <class T, class Spec>
nb::object value_out(const T& v, const Spec& spec) {
  if constexpr (std::is_enum_v<T>) return nb::str(spec.names[size_t(v)]);
  else return nb::cast(v);
}
}  // namespace

NativeOptions options_in(const nb::handle& o) {
  if (nb::isinstance<NativeOptions>(o)) return nb::cast<const NativeOptions&>(o);
  return parse_options(nb::cast<nb::dict>(o));
}

void bind_options(nb::module_& m) {
  auto cls = nb::class_<NativeOptions>(m, "_NativeOptions",
                                       "Parsed, validated options (the Python API's cache holds these).");
  cls.def("__init__", [](NativeOptions* self, const nb::dict& d) { new (self) NativeOptions(parse_options(d)); },
          nb::arg("options"));
  visit_all([&](const char* name, auto part, auto member, const auto& spec) {
    cls.def_prop_ro(name, [part, member, spec](const NativeOptions& o) { return value_out((o.*part).*member, spec); });
  });
  // The tables: (name, kind, default, lo, hi, lo_open, hi_open, choices) per option, in the structs' order.
  m.def("_option_fields", []() {
    const NativeOptions def;
    nb::list out;
    visit_all([&](const char* name, auto part, auto member, const auto& spec) {
      using T = std::decay_t<decltype((def.*part).*member)>;
      using Spec = std::decay_t<decltype(spec)>;
      nb::dict f;
      f["name"] = name;
      f["default"] = value_out((def.*part).*member, spec);
      if constexpr (std::is_same_v<Spec, OptionRange>) {
        f["kind"] = kind_name<T>();
        if constexpr (!std::is_same_v<T, bool>) {
          f["lo"] = spec.lo; f["hi"] = spec.hi; f["lo_open"] = spec.lo_open; f["hi_open"] = spec.hi_open;
        }
      } else {
        f["kind"] = "choice";
        nb::list c;
        for (const char* s : spec.names) c.append(s);
        f["choices"] = c;
      }
      out.append(f);
    });
    return out;
  }, "The native options' field table (name, kind, default, range or choices), in the structs' order.");
}
