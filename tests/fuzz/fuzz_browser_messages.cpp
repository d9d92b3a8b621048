// libFuzzer target: the headset page's message parser. Whatever the page (or anyone holding the
// token) sends, the answer is a message or a reason, never an exception or a crash; a pose it
// takes prints back as a pose it takes again, the same.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <string_view>

#include "app/browser/messages.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using namespace avaloha::app::browser;
  std::string why;
  const auto m =
      parse_page_message(std::string_view(reinterpret_cast<const char*>(data), size), why);
  if (!m) {
    if (why.empty()) std::abort();  // a refusal always says why
    return 0;
  }
  if (m->kind == PageKind::kPose) {
    const auto again = parse_page_message(pose_json(m->pose), why);
    if (!again || again->pose.seq != m->pose.seq || again->pose.buttons != m->pose.buttons ||
        again->pose.tracked != m->pose.tracked ||
        again->pose.head.position != m->pose.head.position)
      std::abort();
  }
  return 0;
}
