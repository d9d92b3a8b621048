#include "hal/json_file.hpp"

#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace avaloha::hal {

using nlohmann::json;

std::string json_message(const json::exception& e) {
  std::string m = e.what();
  if (m.rfind("[json.exception.", 0) == 0) {
    if (const auto end = m.find("] "); end != std::string::npos) m.erase(0, end + 2);
  }
  return m;
}

json read_json_file(const std::string& path, const std::string& what) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(path, ec))
    throw JsonFileError(what + " " + path + " is a folder, not a file");
  std::ifstream in(path);
  if (!in)
    throw JsonFileError(what + " " + path + " cannot be read (" + std::strerror(errno) + ")");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw JsonFileError(what + " " + path + " cannot be read");
  try {
    return json::parse(text.str());
  } catch (const json::exception& e) {  // syntax, and numbers past a double (1e400)
    throw JsonFileError(what + " " + path + " is not valid JSON: " + json_message(e));
  }
}

namespace {
[[noreturn]] void wrong(const std::string& where, const std::string& key, const char* want,
                        const json& v) {
  throw JsonFileError(where + ": '" + key + "' must be " + want + " (got " + v.dump() + ")");
}
const json* find(const json& obj, const std::string& key, const std::string& where) {
  if (!obj.is_object())
    throw JsonFileError(where + " must be a JSON object (got " + obj.dump() + ")");
  const auto it = obj.find(key);
  return it == obj.end() || it->is_null() ? nullptr : &*it;
}
}  // namespace

std::string string_field(const json& obj, const std::string& key, const std::string& fallback,
                         const std::string& where) {
  const json* v = find(obj, key, where);
  if (!v) return fallback;
  if (!v->is_string()) wrong(where, key, "a string", *v);
  return v->get<std::string>();
}

bool bool_field(const json& obj, const std::string& key, bool fallback, const std::string& where) {
  const json* v = find(obj, key, where);
  if (!v) return fallback;
  if (!v->is_boolean()) wrong(where, key, "true or false", *v);
  return v->get<bool>();
}

double number_field(const json& obj, const std::string& key, double fallback,
                    const std::string& where) {
  const json* v = find(obj, key, where);
  if (!v) return fallback;
  if (!v->is_number() || !std::isfinite(v->get<double>())) wrong(where, key, "a number", *v);
  return v->get<double>();
}

std::int64_t int_field(const json& obj, const std::string& key, std::int64_t fallback,
                       std::int64_t lo, std::int64_t hi, const std::string& where) {
  const json* v = find(obj, key, where);
  if (!v) return fallback;
  const std::string want = "a whole number in " + std::to_string(lo) + ".." + std::to_string(hi);
  if (v->is_number_unsigned()) {
    const auto u = v->get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(hi)) wrong(where, key, want.c_str(), *v);
    return static_cast<std::int64_t>(u);
  }
  if (v->is_number_integer()) {
    const auto i = v->get<std::int64_t>();
    if (i < lo || i > hi) wrong(where, key, want.c_str(), *v);
    return i;
  }
  if (v->is_number_float()) {  // 3.0 is whole; 3.7 and 1e30 are not
    const double d = v->get<double>();
    if (std::floor(d) == d && d >= static_cast<double>(lo) && d <= static_cast<double>(hi))
      return static_cast<std::int64_t>(d);
  }
  wrong(where, key, want.c_str(), *v);
}

}  // namespace avaloha::hal
