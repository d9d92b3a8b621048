// JSON files and fields read with errors that name the file, the key and what was there.
#include "hal/json_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <limits>

namespace {

namespace fs = std::filesystem;
using avaloha::hal::JsonFileError;
using nlohmann::json;

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const JsonFileError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(JsonFile, AFileThatCannotBeReadOrParsedIsNamedWithWhereItWentWrong) {
  const auto dir = fs::path(::testing::TempDir()) / ("avaloha_json_" + std::to_string(getpid()));
  fs::create_directories(dir);
  using avaloha::hal::read_json_file;
  EXPECT_EQ(error_of([&] { read_json_file(dir.string(), "calibration file"); }),
            "calibration file " + dir.string() + " is a folder, not a file");
  EXPECT_NE(error_of([&] {
              read_json_file((dir / "none.json").string(), "index");
            }).find("none.json cannot be read (No such file or directory)"),
            std::string::npos);
  std::ofstream(dir / "bad.json") << "{\n  \"a\": 1,\n  \"b\": tru\n}";
  const auto e = error_of([&] { read_json_file((dir / "bad.json").string(), "config"); });
  EXPECT_NE(e.find("bad.json is not valid JSON: parse error at line 4, column 0"),
            std::string::npos)
      << e;
  EXPECT_EQ(e.find("[json.exception"), std::string::npos) << "nlohmann's tag stays out: " << e;
  std::ofstream(dir / "huge.json") << "{\"ticks\": 1e400}";
  EXPECT_NE(error_of([&] {
              read_json_file((dir / "huge.json").string(), "config");
            }).find("number overflow parsing '1e400'"),
            std::string::npos);
  std::ofstream(dir / "good.json") << "{\"a\": [1, 2]}";
  EXPECT_EQ(read_json_file((dir / "good.json").string(), "x")["a"][1], 2);
  fs::remove_all(dir);
}

TEST(JsonFile, FieldsOfTheWrongTypeOrOutOfRangeNameTheKeyAndTheValue) {
  const json j = json::parse(
      R"({"n": 3.7, "neg": -1, "big": 1e12, "whole": 12.0, "s": 5, "b": 1, "ok": 7, "u": 18446744073709551615, "t": "x"})");
  using avaloha::hal::int_field;
  EXPECT_EQ(error_of([&] { int_field(j, "n", 0, 0, 100, "f.json"); }),
            "f.json: 'n' must be a whole number in 0..100 (got 3.7)");
  EXPECT_EQ(error_of([&] { int_field(j, "neg", 0, 0, 100, "f.json"); }),
            "f.json: 'neg' must be a whole number in 0..100 (got -1)");
  EXPECT_NE(error_of([&] { int_field(j, "big", 0, 0, 1'000'000, "f.json"); }).find("'big' must be"),
            std::string::npos);
  EXPECT_NE(error_of([&] {
              int_field(j, "u", 0, 0, std::numeric_limits<std::int64_t>::max(), "f.json");
            }).find("'u' must be"),
            std::string::npos)
      << "2^64-1 does not wrap to -1";
  EXPECT_EQ(int_field(j, "whole", 0, 0, 100, "f.json"), 12);
  EXPECT_EQ(int_field(j, "ok", 0, 0, 100, "f.json"), 7);
  EXPECT_EQ(int_field(j, "absent", 42, 0, 100, "f.json"), 42);
  EXPECT_EQ(error_of([&] { avaloha::hal::string_field(j, "s", "", "f.json"); }),
            "f.json: 's' must be a string (got 5)");
  EXPECT_EQ(error_of([&] { avaloha::hal::bool_field(j, "b", false, "f.json"); }),
            "f.json: 'b' must be true or false (got 1)");
  EXPECT_EQ(error_of([&] { avaloha::hal::number_field(j, "t", 0, "f.json"); }),
            "f.json: 't' must be a number (got \"x\")")
      << "a string is not a number";
  EXPECT_EQ(error_of([&] { avaloha::hal::int_field(json::array(), "a", 0, 0, 1, "f.json"); }),
            "f.json must be a JSON object (got [])");
}

}  // namespace
