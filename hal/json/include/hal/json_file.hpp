// Reading JSON files and fields with errors that name the file, the key and what to do.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <string_view>

namespace avaloha::hal {

// Thrown for a file that is missing, a folder, a FIFO or device, too large or unreadable; what()
// is one line naming the file and what to do.
class FileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Thrown for a file that is missing, a folder, unreadable, not JSON, or has a field of the wrong
// type; what() is one line naming the file (and the key where there is one).
class JsonFileError : public FileError {
 public:
  using FileError::FileError;
};

// Every file this stack reads by name goes through these: only a regular file, at most
// MAX_BYTES, is read. A FIFO would hang the reader, /dev/zero feed it for ever, a folder give
// a library's message without the file's name. WHAT names the file for the user.
inline constexpr std::uintmax_t kMaxSettingsBytes = 64ull << 20;  // configs, calibrations
void require_regular_file(const std::string& path, const std::string& what,
                          std::uintmax_t max_bytes);
std::string read_regular_file(const std::string& path, const std::string& what,
                              std::uintmax_t max_bytes);

// BYTES as a terminal may show them in an error: control and non-ASCII bytes as \xNN (an ESC
// from a binary file must not reach the terminal), cut at MAX characters with "...".
std::string printable(std::string_view bytes, std::size_t max = 60);

// nlohmann's message without its "[json.exception.parse_error.101] " prefix.
std::string json_message(const nlohmann::json::exception& e);

// Reads (as read_regular_file, at most kMaxSettingsBytes) and parses PATH, at most 256 levels
// deep (a 100,000-deep file would overflow the stack of whoever walks it). WHAT names the file for
// the user ("calibration file", "checkpoint settings"): "WHAT PATH is a folder, not a file", "...
// cannot be read (No such file ...)",
// "... is not valid JSON: parse error at line 2, column 5: ...".
nlohmann::json read_json_file(const std::string& path, const std::string& what);

// Typed fields of an object, each error naming WHERE (the file and the object) and the key:
// a missing key gives the default; a key of another type (or a number that is not a whole one
// in range, for the integer readers) throws JsonFileError.
std::string string_field(const nlohmann::json& obj, const std::string& key,
                         const std::string& fallback, const std::string& where);
bool bool_field(const nlohmann::json& obj, const std::string& key, bool fallback,
                const std::string& where);
double number_field(const nlohmann::json& obj, const std::string& key, double fallback,
                    const std::string& where);
std::int64_t int_field(const nlohmann::json& obj, const std::string& key, std::int64_t fallback,
                       std::int64_t lo, std::int64_t hi, const std::string& where);

}  // namespace avaloha::hal
