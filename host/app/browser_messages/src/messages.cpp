// The page's messages: one schema per type, every key known, every number finite and in range.
#include "app/browser/messages.hpp"

#include <cmath>
#include <initializer_list>
#include <nlohmann/json.hpp>
#include <set>

namespace avaloha::app::browser {

namespace {

using nlohmann::json;
namespace tp = host::teleop;

struct Refusal {
  std::string why;
};

// Every key of `j` is one of `allowed`, and every one of `required` is there.
void keys(const json& j, const char* type, std::initializer_list<const char*> required,
          std::initializer_list<const char*> optional = {}) {
  for (const char* k : required)
    if (!j.contains(k)) throw Refusal{std::string(type) + ": missing \"" + k + "\""};
  for (auto it = j.begin(); it != j.end(); ++it) {
    bool known = it.key() == "type";
    for (const char* k : required)
      known = known || it.key() == k;
    for (const char* k : optional)
      known = known || it.key() == k;
    if (!known) throw Refusal{std::string(type) + ": unknown key \"" + it.key() + "\""};
  }
}

double number(const json& j, const char* type, const char* key) {
  if (!j.is_number()) throw Refusal{std::string(type) + ": " + key + " must be a number"};
  const double v = j.get<double>();
  if (!std::isfinite(v)) throw Refusal{std::string(type) + ": " + key + " must be finite"};
  return v;
}

std::int64_t integer(const json& j, const char* type, const char* key, std::int64_t lo,
                     std::int64_t hi) {
  if (!j.is_number_integer())
    throw Refusal{std::string(type) + ": " + key + " must be a whole number"};
  const std::int64_t v = j.is_number_unsigned() && j.get<std::uint64_t>() > 9007199254740991ull
                             ? hi + 1
                             : j.get<std::int64_t>();
  if (v < lo || v > hi)
    throw Refusal{std::string(type) + ": " + key + " out of range " + std::to_string(lo) + ".." +
                  std::to_string(hi)};
  return v;
}

std::string text(const json& j, const char* type, const char* key, std::size_t max) {
  if (!j.is_string()) throw Refusal{std::string(type) + ": " + key + " must be a string"};
  const auto& s = j.get_ref<const std::string&>();
  if (s.size() > max)
    throw Refusal{std::string(type) + ": " + key + " longer than " + std::to_string(max)};
  return s;
}

template <std::size_t N>
std::array<double, N> numbers(const json& j, const char* type, const char* key) {
  if (!j.is_array() || j.size() != N)
    throw Refusal{std::string(type) + ": " + key + " needs " + std::to_string(N) + " numbers"};
  std::array<double, N> out{};
  for (std::size_t i = 0; i < N; ++i)
    out[i] = number(j[i], type, key);
  return out;
}

tp::XrPose pose(const json& j, const char* key) {
  const auto v = numbers<7>(j, "pose", key);
  tp::XrPose p;
  p.position = {v[0], v[1], v[2]};
  p.orientation = {v[3], v[4], v[5], v[6]};
  return p;
}

PageMessage parse(const json& j) {
  if (!j.is_object()) throw Refusal{"a message is a JSON object"};
  if (!j.contains("type") || !j["type"].is_string())
    throw Refusal{"a message needs \"type\" (a string)"};
  const std::string& type = j["type"].get_ref<const std::string&>();
  PageMessage m;
  if (type == "pose") {
    m.kind = PageKind::kPose;
    keys(j, "pose", {"seq", "t", "head", "left", "right", "tracked", "trigger", "grip", "buttons"});
    m.pose.seq = integer(j["seq"], "pose", "seq", 0, 9007199254740991);
    m.pose.stamp_ms = number(j["t"], "pose", "t");
    m.pose.head = pose(j["head"], "head");
    m.pose.left = pose(j["left"], "left");
    m.pose.right = pose(j["right"], "right");
    m.pose.tracked = static_cast<std::uint8_t>(integer(j["tracked"], "pose", "tracked", 0, 7));
    m.pose.trigger = numbers<2>(j["trigger"], "pose", "trigger");
    m.pose.grip = numbers<2>(j["grip"], "pose", "grip");
    m.pose.buttons = static_cast<std::uint32_t>(integer(j["buttons"], "pose", "buttons", 0, 15));
  } else if (type == "hello") {
    m.kind = PageKind::kHello;
    keys(j, "hello", {"codecs", "mode"});
    if (!j["codecs"].is_array() || j["codecs"].size() > 8)
      throw Refusal{"hello: codecs must be a list of at most 8 names"};
    for (const auto& c : j["codecs"]) {
      const std::string name = text(c, "hello", "codecs", 16);
      if (name != "h264" && name != "vp8")
        throw Refusal{"hello: codec \"" + name + "\" is not h264 or vp8"};
      m.codecs.push_back(name);
    }
    m.mode = text(j["mode"], "hello", "mode", 16);
    if (m.mode != "xr" && m.mode != "desktop") throw Refusal{"hello: mode must be xr or desktop"};
  } else if (type == "answer") {
    m.kind = PageKind::kAnswer;
    keys(j, "answer", {"sdp"});
    m.sdp = text(j["sdp"], "answer", "sdp", kMaxMessageBytes);
    if (m.sdp.rfind("v=0", 0) != 0) throw Refusal{"answer: sdp does not start with v=0"};
  } else if (type == "ice") {
    m.kind = PageKind::kIce;
    keys(j, "ice", {"candidate", "mline"}, {"mid"});
    m.candidate = text(j["candidate"], "ice", "candidate", 1024);
    m.mline = static_cast<int>(integer(j["mline"], "ice", "mline", 0, 15));
    if (j.contains("mid")) m.sdp_mid = text(j["mid"], "ice", "mid", 64);
  } else if (type == "pong") {
    m.kind = PageKind::kPong;
    keys(j, "pong", {"ping", "t"}, {"epoch"});
    m.ping = integer(j["ping"], "pong", "ping", 0, 9007199254740991);
    m.page_ms = number(j["t"], "pong", "t");
    if (j.contains("epoch")) m.epoch_ms = number(j["epoch"], "pong", "epoch");
  } else if (type == "timings") {
    m.kind = PageKind::kTimings;
    keys(j, "timings", {"frames"}, {"rtp", "anchors"});
    auto rows = [&](const char* key, std::int64_t max_id, std::vector<FrameTiming>& out) {
      const json& f = j[key];
      if (!f.is_array() || f.size() > kMaxTimingsPerReport)
        throw Refusal{std::string("timings: ") + key + " must be a list of at most " +
                      std::to_string(kMaxTimingsPerReport)};
      for (const auto& row : f) {
        if (!row.is_array() || row.size() != 3)
          throw Refusal{"timings: each frame is [id, decoded_ms, drawn_ms]"};
        out.push_back({integer(row[0], "timings", "id", 0, max_id),
                       number(row[1], "timings", "decoded_ms"),
                       number(row[2], "timings", "drawn_ms")});
      }
    };
    rows("frames", 0xFFFFFF, m.frames);
    if (j.contains("rtp")) rows("rtp", 0xFFFFFFFFll, m.rtp_frames);
    if (j.contains("anchors")) {
      const json& a = j["anchors"];
      if (!a.is_array() || a.size() > 16)
        throw Refusal{"timings: anchors must be a list of at most 16 [rtp, id]"};
      for (const auto& row : a) {
        if (!row.is_array() || row.size() != 2) throw Refusal{"timings: an anchor is [rtp, id]"};
        m.anchors.emplace_back(
            static_cast<std::uint32_t>(integer(row[0], "timings", "anchor rtp", 0, 0xFFFFFFFFll)),
            integer(row[1], "timings", "anchor id", 0, 0xFFFFFF));
      }
    }
  } else if (type == "request") {
    m.kind = PageKind::kRequest;
    keys(j, "request", {"what"});
    m.request = text(j["what"], "request", "what", 16);
    static const std::set<std::string> kRequests = {
        "start", "stop", "discard", "take_left", "take_right", "give_left", "give_right"};
    if (!kRequests.count(m.request))
      throw Refusal{
          "request: what must be start, stop, discard, take_left, take_right, give_left or "
          "give_right"};
  } else if (type == "video") {
    m.kind = PageKind::kVideo;
    keys(j, "video", {"mode"});
    m.mode = text(j["mode"], "video", "mode", 16);
    if (m.mode != "webrtc" && m.mode != "jpeg") throw Refusal{"video: mode must be webrtc or jpeg"};
  } else {
    throw Refusal{"unknown message type \"" + type.substr(0, 32) + "\""};
  }
  return m;
}

}  // namespace

const char* page_kind_name(PageKind k) noexcept {
  switch (k) {
    case PageKind::kHello:
      return "hello";
    case PageKind::kPose:
      return "pose";
    case PageKind::kAnswer:
      return "answer";
    case PageKind::kIce:
      return "ice";
    case PageKind::kPong:
      return "pong";
    case PageKind::kTimings:
      return "timings";
    case PageKind::kRequest:
      return "request";
    case PageKind::kVideo:
      return "video";
  }
  return "?";
}

std::optional<PageMessage> parse_page_message(std::string_view text, std::string& why) {
  why.clear();
  if (text.size() > kMaxMessageBytes) {
    why = "message of " + std::to_string(text.size()) + " bytes (at most " +
          std::to_string(kMaxMessageBytes) + ")";
    return std::nullopt;
  }
  // Depth-limited by the schema itself: a nested message is refused below; the parser's own
  // recursion is bounded by the size limit.
  const json j = json::parse(text.begin(), text.end(), nullptr, false);
  if (j.is_discarded()) {
    why = "not JSON";
    return std::nullopt;
  }
  try {
    PageMessage m = parse(j);
    if (m.kind == PageKind::kPose && text.size() > kMaxPoseBytes) {
      why = "pose message of " + std::to_string(text.size()) + " bytes (at most " +
            std::to_string(kMaxPoseBytes) + ")";
      return std::nullopt;
    }
    return m;
  } catch (const Refusal& r) {
    why = r.why;
  } catch (const json::exception& e) {  // a type nlohmann would not convert (never expected)
    why = std::string("malformed: ") + e.what();
  }
  return std::nullopt;
}

std::string pose_json(const tp::Message& m) {
  auto p = [](const tp::XrPose& x) {
    return json::array({x.position[0], x.position[1], x.position[2], x.orientation[0],
                        x.orientation[1], x.orientation[2], x.orientation[3]});
  };
  return json({{"type", "pose"},
               {"seq", m.seq},
               {"t", m.stamp_ms},
               {"head", p(m.head)},
               {"left", p(m.left)},
               {"right", p(m.right)},
               {"tracked", m.tracked},
               {"trigger", {m.trigger[0], m.trigger[1]}},
               {"grip", {m.grip[0], m.grip[1]}},
               {"buttons", m.buttons}})
      .dump();
}

}  // namespace avaloha::app::browser
