// One camera's frames as an MP4 at a constant frame rate, frame k presented at exactly k / fps
// (LeRobot's rule 7: no B-frames, first pts 0, a track timescale that is a multiple of fps), and
// the same files read back frame by frame with their presentation times. On FFmpeg's libraries
// (libavcodec: SVT-AV1 or x264 to encode, dav1d or its own decoders to decode).
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace avaloha::app {

struct VideoError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum class VideoCodec : std::uint8_t { kAv1, kH264 };
const char* video_codec_name(VideoCodec c) noexcept;  // "av1", "h264" (FFmpeg's stream names)

struct Mp4Options {
  VideoCodec codec = VideoCodec::kAv1;
  int gop = 2;      // a keyframe every gop frames (LeRobot's default: random access for training)
  int crf = 30;     // LeRobot's default quality
  int preset = 12;  // SVT-AV1's speed preset (LeRobot's default); x264 uses "veryfast"
  int threads = 0;  // 0: the encoder's own choice
};

// Writes `path` (beside it first, renamed into place by finish(): never a half file under the
// name). Throws VideoError naming the file and what failed (no encoder for the codec, odd size).
class Mp4Writer {
 public:
  Mp4Writer(const std::string& path, int width, int height, int fps, const Mp4Options& options);
  ~Mp4Writer();
  Mp4Writer(const Mp4Writer&) = delete;
  Mp4Writer& operator=(const Mp4Writer&) = delete;
  // One frame, RGB8 rows top-down, width x height.
  void add(const std::uint8_t* rgb);
  // Drains the encoder, writes the index and renames the file into place.
  void finish();
  std::int64_t frames() const noexcept { return frames_; }
  // Bytes written so far (the encoded frames; the index comes at finish()).
  std::int64_t bytes() const noexcept;
  // The mp4's track timescale (ticks a second) and what one frame lasts in it.
  int timescale() const noexcept;
  // What the stream says of itself, for meta/info.json (video.codec, pix_fmt, ...).
  std::string pix_fmt() const { return "yuv420p"; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::int64_t frames_ = 0;
};

struct DecodedFrame {
  std::vector<std::uint8_t> rgb;  // width x height x 3, rows top-down
  int width = 0, height = 0;
  double pts_s = 0;  // the presentation time, seconds from the file's start
  bool key = false;
};

// Reads an MP4 (or any file FFmpeg demuxes) frame by frame in presentation order.
class Mp4Reader {
 public:
  explicit Mp4Reader(const std::string& path);  // throws VideoError (file, no stream, codec)
  ~Mp4Reader();
  Mp4Reader(const Mp4Reader&) = delete;
  Mp4Reader& operator=(const Mp4Reader&) = delete;
  // The next frame; false at the end. Throws VideoError for a stream that cannot be decoded.
  bool next(DecodedFrame& out);
  std::string codec() const;  // FFmpeg's name of the stream's codec
  int width() const noexcept;
  int height() const noexcept;
  double fps() const noexcept;  // the stream's average frame rate
  int timescale() const noexcept;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace avaloha::app
