// ACT inference latency per policy tick on the CPU (LeRobot's architecture: ResNet-18 width 64,
// d 512, FF 3200, 4 + 1 layers, chunk 50) for 1, 2, 4 and 6 cameras at 240x320 and 480x640,
// against the same architecture in PyTorch eager (python3-torch,
// tests/integration/act_reference.py) on the same machine, both with 2 threads.
#include <benchmark/benchmark.h>

#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/act/policy.hpp"
#include "ratio_reporter.hpp"

namespace {

using avaloha::act::ActConfig;
using avaloha::act::ActPolicy;
using avaloha::act::NormStats;

// The PyTorch eager median for one shape, measured once per shape by the reference script.
double pytorch_ms(int cameras, int h, int w) {
  static std::map<std::vector<int>, double> cache;
  const std::vector<int> key = {cameras, h, w};
  if (cache.count(key)) return cache[key];
  const std::string cmd = "/usr/bin/python3 " + std::string(AVALOHA_ACT_REFERENCE) +
                          " bench --cameras " + std::to_string(cameras) + " --height " +
                          std::to_string(h) + " --width " + std::to_string(w) + " --iters 5";
  std::string out;
  if (FILE* f = popen(cmd.c_str(), "r")) {
    char buf[4096];
    while (fgets(buf, sizeof buf, f))
      out += buf;
    pclose(f);
  }
  double ms = 0;
  try {
    ms = nlohmann::json::parse(out).at("ms_p50").get<double>();
  } catch (const std::exception&) {
    std::fprintf(stderr, "no PyTorch reference (python3-torch missing?): %s\n", out.c_str());
  }
  return cache[key] = ms;
}

void BM_ActInference(benchmark::State& state) {
  const int cameras = static_cast<int>(state.range(0));
  const int h = static_cast<int>(state.range(1)), w = static_cast<int>(state.range(2));
  ActConfig c;  // LeRobot's model
  c.chunk_size = c.n_action_steps = 50;
  for (int i = 0; i < cameras; ++i)
    c.cameras.push_back("cam" + std::to_string(i));
  c.image_height = h;
  c.image_width = w;
  NormStats s = NormStats::imagenet_images(c.cameras);
  s.state_mean.assign(21, 0.f);
  s.state_std.assign(21, 1.f);
  s.action_mean.assign(21, 0.f);
  s.action_std.assign(21, 1.f);
  ActPolicy::set_threads(2);
  const auto policy = ActPolicy::create(c, s, 0);
  std::vector<std::vector<std::uint8_t>> imgs(cameras, std::vector<std::uint8_t>(h * w * 3, 90));
  std::vector<avaloha::hal::FrameView> frames;
  for (auto& im : imgs)
    frames.push_back({im.data(), w, h, 0, 0});
  std::vector<float> joints(21, 0.f);
  policy.predict_chunk(joints, frames);  // warm-up (oneDNN picks its kernels)
  for (auto _ : state)
    benchmark::DoNotOptimize(policy.predict_chunk(joints, frames));
  const double ref = pytorch_ms(cameras, h, w);
  if (ref > 0) state.counters["ref_pytorch_eager_ns"] = ref * 1e6;
  state.counters["tokens"] = 2 + cameras * (h / 32) * (w / 32);
}

BENCHMARK(BM_ActInference)
    ->ArgsProduct({{1, 2, 4, 6}, {240}, {320}})
    ->Args({1, 480, 640})
    ->Args({2, 480, 640})
    ->Args({4, 480, 640})
    ->Args({6, 480, 640})
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3)
    ->UseRealTime();

}  // namespace

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  avaloha::bench::RatioReporter reporter;
  benchmark::RunSpecifiedBenchmarks(&reporter);
  return 0;
}
