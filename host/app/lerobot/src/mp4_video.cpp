// MP4 writing and reading on libavformat / libavcodec / libswscale: the encoder's time base is
// 1/fps and frame k's pts is k, the muxer's track timescale a multiple of fps, so every frame's
// presentation time is exact; no B-frames, so there is no composition offset or edit list.
#include "app/mp4_video.hpp"

#include <cstdio>
#include <filesystem>

extern "C" {
#include <libavcodec/avcodec.h>
#include <libavformat/avformat.h>
#include <libavutil/error.h>
#include <libavutil/imgutils.h>
#include <libavutil/opt.h>
#include <libswscale/swscale.h>
}

namespace avaloha::app {

namespace fs = std::filesystem;

const char* video_codec_name(VideoCodec c) noexcept {
  return c == VideoCodec::kAv1 ? "av1" : "h264";
}

namespace {

// FFmpeg's own chatter (x264's closing statistics, SVT-AV1's banner) off: errors come back as
// VideoError, once, naming the file.
void quiet_ffmpeg() {
  static const bool once = [] {
    av_log_set_level(AV_LOG_ERROR);
    return true;
  }();
  (void)once;
}

std::string av_error(int code) {
  char buf[AV_ERROR_MAX_STRING_SIZE] = {};
  av_strerror(code, buf, sizeof buf);
  return buf;
}

// The track timescale: fps doubled until it is at least 10000, as FFmpeg's own muxer picks it
// (12800 at 50 fps, 15360 at 30): a frame is a whole number of ticks.
int timescale_for(int fps) {
  int t = fps;
  while (t < 10000)
    t *= 2;
  return t;
}

}  // namespace

struct Mp4Writer::Impl {
  std::string path, partial;
  int width = 0, height = 0, fps = 0;
  AVFormatContext* fmt = nullptr;
  AVCodecContext* enc = nullptr;
  AVStream* stream = nullptr;
  AVFrame* frame = nullptr;
  AVPacket* packet = nullptr;
  SwsContext* sws = nullptr;
  bool header = false, finished = false;

  ~Impl() {
    if (sws) sws_freeContext(sws);
    av_packet_free(&packet);
    av_frame_free(&frame);
    avcodec_free_context(&enc);
    if (fmt) {
      if (fmt->pb) avio_closep(&fmt->pb);
      avformat_free_context(fmt);
    }
    if (!finished && !partial.empty()) {
      std::error_code ec;
      fs::remove(partial, ec);
    }
  }
  [[noreturn]] void fail(const std::string& what, int code = 0) const {
    throw VideoError(path + ": " + what + (code ? " (" + av_error(code) + ")" : ""));
  }
  void drain(bool flush) {
    int r = avcodec_send_frame(enc, flush ? nullptr : frame);
    if (r < 0 && !(flush && r == AVERROR_EOF)) fail("the encoder refused a frame", r);
    for (;;) {
      r = avcodec_receive_packet(enc, packet);
      if (r == AVERROR(EAGAIN) || r == AVERROR_EOF) return;
      if (r < 0) fail("the encoder failed", r);
      av_packet_rescale_ts(packet, enc->time_base, stream->time_base);
      packet->stream_index = stream->index;
      r = av_interleaved_write_frame(fmt, packet);
      if (r < 0) fail("could not write a frame (disk full?)", r);
    }
  }
};

Mp4Writer::Mp4Writer(const std::string& path, int width, int height, int fps,
                     const Mp4Options& options)
    : impl_(std::make_unique<Impl>()) {
  quiet_ffmpeg();
  Impl& m = *impl_;
  m.path = path;
  m.partial = path + ".partial";
  m.width = width;
  m.height = height;
  m.fps = fps;
  if (width <= 0 || height <= 0 || width % 2 || height % 2)
    m.fail("a " + std::to_string(width) + "x" + std::to_string(height) +
           " frame: yuv420p needs an even width and height");
  if (fps <= 0) m.fail("fps must be a whole number > 0");
  const char* name = options.codec == VideoCodec::kAv1 ? "libsvtav1" : "libx264";
  const AVCodec* codec = avcodec_find_encoder_by_name(name);
  if (!codec)
    m.fail(std::string("this FFmpeg has no ") + name + " encoder; use --codec " +
           (options.codec == VideoCodec::kAv1 ? "h264" : "av1"));
  int r = avformat_alloc_output_context2(&m.fmt, nullptr, "mp4", m.partial.c_str());
  if (r < 0 || !m.fmt) m.fail("no mp4 muxer", r);
  m.stream = avformat_new_stream(m.fmt, nullptr);
  m.enc = avcodec_alloc_context3(codec);
  m.frame = av_frame_alloc();
  m.packet = av_packet_alloc();
  if (!m.stream || !m.enc || !m.frame || !m.packet) m.fail("out of memory");
  m.enc->width = width;
  m.enc->height = height;
  m.enc->pix_fmt = AV_PIX_FMT_YUV420P;
  m.enc->time_base = AVRational{1, fps};
  m.enc->framerate = AVRational{fps, 1};
  m.enc->gop_size = std::max(1, options.gop);
  m.enc->max_b_frames = 0;
  m.enc->thread_count = options.threads;
  if (m.fmt->oformat->flags & AVFMT_GLOBALHEADER) m.enc->flags |= AV_CODEC_FLAG_GLOBAL_HEADER;
  AVDictionary* opts = nullptr;
  av_dict_set_int(&opts, "crf", options.crf, 0);
  if (options.codec == VideoCodec::kAv1) {
    av_dict_set_int(&opts, "preset", options.preset, 0);
  } else {
    av_dict_set(&opts, "preset", "veryfast", 0);
    av_dict_set(&opts, "x264-params", "bframes=0", 0);
  }
  r = avcodec_open2(m.enc, codec, &opts);
  av_dict_free(&opts);
  if (r < 0) m.fail(std::string("could not open the ") + name + " encoder", r);
  r = avcodec_parameters_from_context(m.stream->codecpar, m.enc);
  if (r < 0) m.fail("codec parameters", r);
  m.stream->time_base = AVRational{1, timescale_for(fps)};
  m.stream->avg_frame_rate = AVRational{fps, 1};
  r = avio_open(&m.fmt->pb, m.partial.c_str(), AVIO_FLAG_WRITE);
  if (r < 0) m.fail("could not create the file", r);
  AVDictionary* mux = nullptr;
  av_dict_set_int(&mux, "video_track_timescale", timescale_for(fps), 0);
  av_dict_set(&mux, "movflags", "+faststart", 0);
  r = avformat_write_header(m.fmt, &mux);
  av_dict_free(&mux);
  if (r < 0) m.fail("could not write the mp4 header", r);
  m.header = true;
  m.frame->format = AV_PIX_FMT_YUV420P;
  m.frame->width = width;
  m.frame->height = height;
  r = av_frame_get_buffer(m.frame, 0);
  if (r < 0) m.fail("frame buffer", r);
  m.sws = sws_getContext(width, height, AV_PIX_FMT_RGB24, width, height, AV_PIX_FMT_YUV420P,
                         SWS_BILINEAR, nullptr, nullptr, nullptr);
  if (!m.sws) m.fail("no RGB -> yuv420p converter");
}

Mp4Writer::~Mp4Writer() = default;

std::int64_t Mp4Writer::bytes() const noexcept {
  return impl_->fmt && impl_->fmt->pb ? avio_tell(impl_->fmt->pb) : 0;
}

int Mp4Writer::timescale() const noexcept {
  return timescale_for(impl_->fps);
}

void Mp4Writer::add(const std::uint8_t* rgb) {
  Impl& m = *impl_;
  if (m.finished) m.fail("a frame after finish()");
  const int r = av_frame_make_writable(m.frame);
  if (r < 0) m.fail("frame buffer", r);
  const std::uint8_t* src[1] = {rgb};
  const int stride[1] = {3 * m.width};
  sws_scale(m.sws, src, stride, 0, m.height, m.frame->data, m.frame->linesize);
  m.frame->pts = frames_;
  m.drain(false);
  ++frames_;
}

void Mp4Writer::finish() {
  Impl& m = *impl_;
  if (m.finished) return;
  m.drain(true);
  int r = av_write_trailer(m.fmt);
  if (r < 0) m.fail("could not write the mp4 index", r);
  r = avio_closep(&m.fmt->pb);
  if (r < 0) m.fail("could not close the file", r);
  std::error_code ec;
  fs::rename(m.partial, m.path, ec);
  if (ec) m.fail("could not move " + m.partial + " into place: " + ec.message());
  m.finished = true;
}

struct Mp4Reader::Impl {
  std::string path;
  AVFormatContext* fmt = nullptr;
  AVCodecContext* dec = nullptr;
  AVPacket* packet = nullptr;
  AVFrame* frame = nullptr;
  SwsContext* sws = nullptr;
  int stream = -1;
  bool eof = false;
  ~Impl() {
    if (sws) sws_freeContext(sws);
    av_frame_free(&frame);
    av_packet_free(&packet);
    avcodec_free_context(&dec);
    if (fmt) avformat_close_input(&fmt);
  }
  [[noreturn]] void fail(const std::string& what, int code = 0) const {
    throw VideoError(path + ": " + what + (code ? " (" + av_error(code) + ")" : ""));
  }
};

Mp4Reader::Mp4Reader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  quiet_ffmpeg();
  Impl& m = *impl_;
  m.path = path;
  int r = avformat_open_input(&m.fmt, path.c_str(), nullptr, nullptr);
  if (r < 0) m.fail("not a video file FFmpeg can open", r);
  r = avformat_find_stream_info(m.fmt, nullptr);
  if (r < 0) m.fail("no stream information", r);
  const AVCodec* codec = nullptr;
  m.stream = av_find_best_stream(m.fmt, AVMEDIA_TYPE_VIDEO, -1, -1, &codec, 0);
  if (m.stream < 0) m.fail("no video stream");
  if (!codec)
    m.fail(std::string("this FFmpeg cannot decode its codec '") +
           avcodec_get_name(m.fmt->streams[m.stream]->codecpar->codec_id) + "'");
  m.dec = avcodec_alloc_context3(codec);
  m.packet = av_packet_alloc();
  m.frame = av_frame_alloc();
  if (!m.dec || !m.packet || !m.frame) m.fail("out of memory");
  r = avcodec_parameters_to_context(m.dec, m.fmt->streams[m.stream]->codecpar);
  if (r < 0) m.fail("codec parameters", r);
  r = avcodec_open2(m.dec, codec, nullptr);
  if (r < 0) m.fail(std::string("could not open the decoder for ") + codec->name, r);
}

Mp4Reader::~Mp4Reader() = default;

std::string Mp4Reader::codec() const {
  return avcodec_get_name(impl_->fmt->streams[impl_->stream]->codecpar->codec_id);
}
int Mp4Reader::width() const noexcept {
  return impl_->fmt->streams[impl_->stream]->codecpar->width;
}
int Mp4Reader::height() const noexcept {
  return impl_->fmt->streams[impl_->stream]->codecpar->height;
}
double Mp4Reader::fps() const noexcept {
  return av_q2d(impl_->fmt->streams[impl_->stream]->avg_frame_rate);
}
int Mp4Reader::timescale() const noexcept {
  return impl_->fmt->streams[impl_->stream]->time_base.den;
}

bool Mp4Reader::next(DecodedFrame& out) {
  Impl& m = *impl_;
  for (;;) {
    int r = avcodec_receive_frame(m.dec, m.frame);
    if (r == 0) {
      const AVStream* s = m.fmt->streams[m.stream];
      const std::int64_t pts =
          m.frame->best_effort_timestamp != AV_NOPTS_VALUE ? m.frame->best_effort_timestamp : 0;
      out.pts_s = static_cast<double>(pts) * av_q2d(s->time_base);
      out.key = m.frame->key_frame != 0;
      out.width = m.frame->width;
      out.height = m.frame->height;
      m.sws = sws_getCachedContext(
          m.sws, out.width, out.height, static_cast<AVPixelFormat>(m.frame->format), out.width,
          out.height, AV_PIX_FMT_RGB24, SWS_BILINEAR, nullptr, nullptr, nullptr);
      if (!m.sws) m.fail("no converter from its pixel format to RGB");
      out.rgb.resize(static_cast<std::size_t>(out.width) * out.height * 3);
      std::uint8_t* dst[1] = {out.rgb.data()};
      const int stride[1] = {3 * out.width};
      sws_scale(m.sws, m.frame->data, m.frame->linesize, 0, out.height, dst, stride);
      av_frame_unref(m.frame);
      return true;
    }
    if (r == AVERROR_EOF) return false;
    if (r != AVERROR(EAGAIN)) m.fail("the decoder failed", r);
    if (m.eof) {
      r = avcodec_send_packet(m.dec, nullptr);
      if (r < 0 && r != AVERROR_EOF) m.fail("the decoder failed", r);
      continue;
    }
    r = av_read_frame(m.fmt, m.packet);
    if (r == AVERROR_EOF) {
      m.eof = true;
      avcodec_send_packet(m.dec, nullptr);
      continue;
    }
    if (r < 0) m.fail("could not read a packet (a torn file?)", r);
    if (m.packet->stream_index == m.stream) {
      r = avcodec_send_packet(m.dec, m.packet);
      av_packet_unref(m.packet);
      if (r < 0 && r != AVERROR(EAGAIN)) m.fail("the decoder refused a packet", r);
    } else {
      av_packet_unref(m.packet);
    }
  }
}

}  // namespace avaloha::app
