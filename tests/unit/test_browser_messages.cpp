// The headset page's messages: what the host takes, and every way a message is turned away.
#include <gtest/gtest.h>

#include <string>

#include "app/browser/messages.hpp"

namespace {

using namespace avaloha::app::browser;
namespace tp = avaloha::host::teleop;

tp::Message sample() {
  tp::Message m;
  m.seq = 42;
  m.stamp_ms = 1234.5;
  m.head.position = {0.1, 1.6, -0.2};
  m.head.orientation = {0, 0.38268343, 0, 0.92387953};
  m.left.position = {-0.2, 1.2, -0.4};
  m.right.position = {0.2, 1.2, -0.4};
  m.tracked = 7;
  m.trigger = {0.25, 1};
  m.grip = {0, 0.75};
  m.buttons = 1 | 2;
  return m;
}

TEST(BrowserMessages, APoseAsThePageWritesItIsTakenWithEveryField) {
  std::string why;
  const auto p = parse_page_message(pose_json(sample()), why);
  ASSERT_TRUE(p) << why;
  EXPECT_EQ(p->kind, PageKind::kPose);
  EXPECT_EQ(p->pose.seq, 42);
  EXPECT_DOUBLE_EQ(p->pose.stamp_ms, 1234.5);
  EXPECT_DOUBLE_EQ(p->pose.head.position[1], 1.6);
  EXPECT_DOUBLE_EQ(p->pose.head.orientation[1], 0.38268343);
  EXPECT_DOUBLE_EQ(p->pose.right.position[2], -0.4);
  EXPECT_EQ(p->pose.tracked, 7);
  EXPECT_DOUBLE_EQ(p->pose.trigger[0], 0.25);
  EXPECT_DOUBLE_EQ(p->pose.grip[1], 0.75);
  EXPECT_EQ(p->pose.buttons, 3u);
}

TEST(BrowserMessages, EveryOtherTypeIsTakenWithItsFields) {
  std::string why;
  auto m = parse_page_message(R"({"type":"hello","codecs":["h264","vp8"],"mode":"xr"})", why);
  ASSERT_TRUE(m) << why;
  EXPECT_EQ(m->codecs.size(), 2u);
  m = parse_page_message(R"({"type":"answer","sdp":"v=0\r\no=- 1 2 IN IP4 0.0.0.0\r\n"})", why);
  ASSERT_TRUE(m) << why;
  EXPECT_EQ(m->kind, PageKind::kAnswer);
  m = parse_page_message(
      R"({"type":"ice","candidate":"candidate:1 1 udp 1 1.2.3.4 5 typ host","mline":0})", why);
  ASSERT_TRUE(m) << why;
  m = parse_page_message(R"({"type":"pong","ping":7,"t":99.5})", why);
  ASSERT_TRUE(m) << why;
  EXPECT_EQ(m->ping, 7);
  m = parse_page_message(R"({"type":"timings","frames":[[10,1.5,2.5],[11,3,4]]})", why);
  ASSERT_TRUE(m) << why;
  ASSERT_EQ(m->frames.size(), 2u);
  EXPECT_EQ(m->frames[1].id, 11);
  EXPECT_DOUBLE_EQ(m->frames[1].drawn_ms, 4);
  m = parse_page_message(R"({"type":"request","what":"discard"})", why);
  ASSERT_TRUE(m) << why;
  m = parse_page_message(R"({"type":"video","mode":"jpeg"})", why);
  ASSERT_TRUE(m) << why;
}

TEST(BrowserMessages, MalformedMessagesAreTurnedAwayWithTheReason) {
  struct Case {
    const char* text;
    const char* why;
  };
  const Case cases[] = {
      {"not json", "not JSON"},
      {"[1,2]", "a message is a JSON object"},
      {R"({"seq":1})", "needs \"type\""},
      {R"({"type":"teleport"})", "unknown message type"},
      {R"({"type":"pose","seq":1})", "missing"},
      {R"({"type":"request","what":"start","extra":1})", "unknown key \"extra\""},
      {R"({"type":"request","what":"explode"})", "start, stop, discard, take_left"},
      {R"({"type":"hello","codecs":["h265"],"mode":"xr"})", "not h264 or vp8"},
      {R"({"type":"hello","codecs":[],"mode":"tv"})", "xr or desktop"},
      {R"({"type":"answer","sdp":"hello"})", "v=0"},
      {R"({"type":"ice","candidate":"c","mline":99})", "out of range"},
      {R"({"type":"pong","ping":-1,"t":0})", "out of range"},
      {R"({"type":"timings","frames":[[1,2]]})", "[id, decoded_ms, drawn_ms]"},
      {R"({"type":"timings","frames":[[1.5,2,3]]})", "whole number"},
  };
  for (const Case& c : cases) {
    std::string why;
    EXPECT_FALSE(parse_page_message(c.text, why)) << c.text;
    EXPECT_NE(why.find(c.why), std::string::npos) << c.text << " -> " << why;
  }
}

TEST(BrowserMessages, PoseFieldsOutOfShapeOrRangeAreTurnedAway) {
  auto with = [](const std::string& key, const std::string& value) {
    std::string s = pose_json(sample());
    const auto at = s.find("\"" + key + "\":");
    const auto from = at + key.size() + 3;
    std::size_t to = from;
    int depth = 0;
    for (; to < s.size(); ++to) {
      if (s[to] == '[') ++depth;
      if (s[to] == ']') --depth;
      if (depth == 0 && (s[to] == ',' || s[to] == '}')) break;
    }
    return s.substr(0, from) + value + s.substr(to);
  };
  const std::pair<std::string, std::string> cases[] = {
      {"head", "[0,0,0,0,0,0]"},
      {"head", "[0,0,0,0,0,0,\"1\"]"},
      {"left", "{}"},
      {"tracked", "8"},
      {"tracked", "1.5"},
      {"buttons", "16"},
      {"buttons", "-1"},
      {"seq", "-3"},
      {"trigger", "[0]"},
      {"grip", "[0,0,0]"},
      {"t", "\"now\""},
      {"seq", "1e300"},
  };
  for (const auto& [key, value] : cases) {
    std::string why;
    const std::string text = with(key, value);
    EXPECT_FALSE(parse_page_message(text, why)) << text;
    EXPECT_FALSE(why.empty());
  }
  // Non-finite numbers are not JSON at all; the gate judges unit quaternions and ranges.
  std::string why;
  EXPECT_FALSE(parse_page_message(with("t", "NaN"), why));
}

TEST(BrowserMessages, MessagesOverTheSizeLimitsAreTurnedAwayBeforeParsing) {
  std::string why;
  const std::string huge =
      R"({"type":"answer","sdp":"v=0)" + std::string(kMaxMessageBytes, 'x') + R"("})";
  EXPECT_FALSE(parse_page_message(huge, why));
  EXPECT_NE(why.find("at most"), std::string::npos) << why;
  // A pose padded past its own limit (a pose never needs 4 KB).
  std::string pose = pose_json(sample());
  pose.insert(1, std::string(kMaxPoseBytes, ' '));
  EXPECT_FALSE(parse_page_message(pose, why));
  EXPECT_NE(why.find("pose message of"), std::string::npos) << why;
  // Nesting deep enough to hurt a recursive parser stays within the size limit and is refused.
  EXPECT_FALSE(parse_page_message(std::string(30000, '[') + std::string(30000, ']'), why));
}

}  // namespace
