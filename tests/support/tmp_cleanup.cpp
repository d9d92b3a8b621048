// Linked into every test program: when its tests pass, what they left in the temporary folder
// under avaloha_* / fwsim_* names that end in this process's id is removed; a failing test keeps
// its files to look at. (ctest runs each test case as its own process, so this is per test.)
#include <gtest/gtest.h>
#include <unistd.h>

#include <cctype>
#include <filesystem>
#include <string>
#include <string_view>

namespace {

namespace fs = std::filesystem;

// "name_1234", "name1234", "name_1234.avi": the id at the end (before one extension), after a
// character that is not a digit.
bool ends_with_id(std::string_view name, std::string_view id) {
  if (const auto dot = name.rfind('.'); dot != std::string_view::npos) name = name.substr(0, dot);
  return name.size() > id.size() && name.substr(name.size() - id.size()) == id &&
         !std::isdigit(static_cast<unsigned char>(name[name.size() - id.size() - 1]));
}

// The app's own mkdtemp folders (avaloha_hil_ + 6 random characters) belong to whichever session
// made them, maybe in another process: never touched here.
bool session_links(std::string_view name) {
  constexpr std::string_view prefix = "avaloha_hil_";
  return name.size() == prefix.size() + 6 && name.substr(0, prefix.size()) == prefix;
}

class TmpCleanup final : public ::testing::Environment {
 public:
  void TearDown() override {
    if (!::testing::UnitTest::GetInstance()->Passed()) return;
    const std::string id = std::to_string(::getpid());
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(fs::temp_directory_path(), ec)) {
      const auto name = e.path().filename().string();
      if (name.rfind("avaloha_", 0) != 0 && name.rfind("fwsim_", 0) != 0) continue;
      if (ends_with_id(name, id) && !session_links(name)) fs::remove_all(e.path(), ec);
    }
  }
};

[[maybe_unused]] ::testing::Environment* const kRegistered =
    ::testing::AddGlobalTestEnvironment(new TmpCleanup);

}  // namespace
