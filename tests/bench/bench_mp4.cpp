// The encoder alone, the reference for the export's throughput (tests/bench/bench_export.py):
// one episode's camera frames, a camera at a time, read into memory first, then timed through
// app::Mp4Writer only (no HDF5, no Parquet, no statistics). Prints one JSON line.
//
//   bench_mp4 EPISODE.hdf5 av1|h264 OUT_DIR
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "app/mp4_video.hpp"
#include "host/episode_reader.hpp"

int main(int argc, char** argv) {
  if (argc != 4) {
    std::fprintf(stderr, "usage: bench_mp4 EPISODE.hdf5 av1|h264 OUT_DIR\n");
    return 2;
  }
  const std::string codec = argv[2];
  if (codec != "av1" && codec != "h264") {
    std::fprintf(stderr, "bench_mp4: codec '%s': av1 or h264\n", argv[2]);
    return 2;
  }
  try {
    const avaloha::host::EpisodeReader ep(argv[1]);
    avaloha::app::Mp4Options o;
    o.codec = codec == "av1" ? avaloha::app::VideoCodec::kAv1 : avaloha::app::VideoCodec::kH264;
    const int fps = static_cast<int>(ep.number_attribute("fps", 25));
    double seconds = 0;
    std::int64_t frames = 0;
    for (const auto& cam : ep.cameras()) {
      std::vector<std::vector<std::uint8_t>> all(static_cast<std::size_t>(ep.ticks()));
      int w = 0, h = 0;
      for (std::int64_t t = 0; t < ep.ticks(); ++t)
        ep.frame(cam, t, all[static_cast<std::size_t>(t)], w, h);
      const auto path = std::filesystem::path(argv[3]) / (cam + ".mp4");
      const auto t0 = std::chrono::steady_clock::now();
      avaloha::app::Mp4Writer wr(path.string(), w, h, fps, o);
      for (const auto& f : all)
        wr.add(f.data());
      wr.finish();
      seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      frames += ep.ticks();
    }
    std::printf("{\"frames\": %lld, \"seconds\": %.6f, \"fps\": %.3f}\n",
                static_cast<long long>(frames), seconds, static_cast<double>(frames) / seconds);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_mp4: %s\n", e.what());
    return 1;
  }
}
