#include "hal/json_file.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdio>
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

namespace {

// Opened without blocking (a FIFO's open waits for a writer), then judged by what it is.
int open_regular(const std::string& path, const std::string& what, std::uintmax_t max_bytes,
                 struct stat& st) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    const int e = errno;
    if (e == EISDIR) throw FileError(what + " " + path + " is a folder, not a file");
    throw FileError(what + " " + path + " cannot be read (" + std::strerror(e) + ")");
  }
  if (::fstat(fd, &st) != 0) {
    const int e = errno;
    ::close(fd);
    throw FileError(what + " " + path + " cannot be read (" + std::strerror(e) + ")");
  }
  if (S_ISDIR(st.st_mode)) {
    ::close(fd);
    throw FileError(what + " " + path + " is a folder, not a file");
  }
  const char* kind = S_ISFIFO(st.st_mode)   ? "a FIFO"
                     : S_ISCHR(st.st_mode)  ? "a character device"
                     : S_ISBLK(st.st_mode)  ? "a block device"
                     : S_ISSOCK(st.st_mode) ? "a socket"
                     : S_ISREG(st.st_mode)  ? nullptr
                                            : "not a regular file";
  if (kind) {
    ::close(fd);
    throw FileError(what + " " + path + " is " + kind + ", not a file: give the file itself");
  }
  if (static_cast<std::uintmax_t>(st.st_size) > max_bytes) {
    ::close(fd);
    throw FileError(what + " " + path + " is " + std::to_string(st.st_size) +
                    " bytes, more than the " + std::to_string(max_bytes) + " a " + what +
                    " may have: is it the right file?");
  }
  return fd;
}

}  // namespace

void require_regular_file(const std::string& path, const std::string& what,
                          std::uintmax_t max_bytes) {
  struct stat st {};
  ::close(open_regular(path, what, max_bytes, st));
}

std::string read_regular_file(const std::string& path, const std::string& what,
                              std::uintmax_t max_bytes) {
  struct stat st {};
  const int fd = open_regular(path, what, max_bytes, st);
  std::string out;
  out.reserve(static_cast<std::size_t>(st.st_size));
  char buf[65536];
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n == 0) break;
    if (n < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd);
      throw FileError(what + " " + path + " cannot be read (" + std::strerror(e) + ")");
    }
    out.append(buf, static_cast<std::size_t>(n));
    if (out.size() > max_bytes) {  // it grows while we read
      ::close(fd);
      throw FileError(what + " " + path + " grew past " + std::to_string(max_bytes) +
                      " bytes while it was read");
    }
  }
  ::close(fd);
  return out;
}

std::string printable(std::string_view bytes, std::size_t max) {
  std::string out;
  for (const char c : bytes) {
    if (out.size() >= max) return out + "...";
    const auto u = static_cast<unsigned char>(c);
    if (u >= 0x20 && u < 0x7f) {
      out += c;
    } else {
      char hex[8];
      std::snprintf(hex, sizeof hex, "\\x%02x", u);
      out += hex;
    }
  }
  return out;
}

json read_json_file(const std::string& path, const std::string& what) {
  std::string text;
  try {
    text = read_regular_file(path, what, kMaxSettingsBytes);
  } catch (const FileError& e) {
    throw JsonFileError(e.what());
  }
  try {
    // Depth bounded as it is read: whoever walks the result recurses.
    const json::parser_callback_t depth = [&](int d, json::parse_event_t, json&) {
      if (d > 256)
        throw JsonFileError(what + " " + path + " nests deeper than 256 levels: not a " + what);
      return true;
    };
    return json::parse(text, depth);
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
  if (v->is_number_unsigned()) {  // every whole number >= 0 from a file is stored unsigned
    const auto u = v->get<std::uint64_t>();
    if (u > static_cast<std::uint64_t>(hi) || (lo > 0 && u < static_cast<std::uint64_t>(lo)))
      wrong(where, key, want.c_str(), *v);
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
