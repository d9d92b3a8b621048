// Linked into every test program: when its tests pass, what they left in the temporary folder
// under avaloha_* / fwsim_* names that end in this process's id is removed; a failing test keeps
// its files to look at. (ctest runs each test case as its own process, so this is per test.)
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <regex>
#include <string>

namespace {

namespace fs = std::filesystem;

class TmpCleanup final : public ::testing::Environment {
 public:
  void TearDown() override {
    if (!::testing::UnitTest::GetInstance()->Passed()) return;
    const std::regex mine("[^0-9]" + std::to_string(::getpid()) + "(\\.[A-Za-z0-9]+)?$");
    // The app's own mkdtemp folders (avaloha_hil_ + 6 random characters) belong to whichever
    // session made them, maybe in another process: never touched here.
    const std::regex session_links("^avaloha_hil_[A-Za-z0-9]{6}$");
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(fs::temp_directory_path(), ec)) {
      const auto name = e.path().filename().string();
      if (name.rfind("avaloha_", 0) != 0 && name.rfind("fwsim_", 0) != 0) continue;
      if (std::regex_search(name, mine) && !std::regex_match(name, session_links))
        fs::remove_all(e.path(), ec);
    }
  }
};

[[maybe_unused]] ::testing::Environment* const kRegistered =
    ::testing::AddGlobalTestEnvironment(new TmpCleanup);

}  // namespace
