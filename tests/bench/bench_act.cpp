// ACT inference latency per policy tick on the CPU (LeRobot's architecture: ResNet-18 width 64,
// d 512, FF 3200, 4 + 1 layers, chunk 50) for 1, 2, 4 and 6 cameras at 240x320 and 480x640:
// ours (the inference plan, and the training module's forward) against the same architecture in
// PyTorch eager (python3-torch, tests/integration/act_reference.py), both with 2 threads,
// interleaved (plan, module, eager, plan, module, eager, ...) over several rounds in one run, so
// a noisy moment hits all three alike. Reports each side's median over the rounds with the
// spread (lowest..highest round), and the ratio of the medians.
//
//   bench_act [--rounds R] [--iters K] [--only CAMERASxHxW] [--json FILE]
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "host/act/policy.hpp"

namespace {

using avaloha::act::ActConfig;
using avaloha::act::ActPolicy;
using avaloha::act::NormStats;
using json = nlohmann::json;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  const auto n = v.size();
  return n == 0 ? 0.0 : (n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]));
}

// One round of the reference: a fresh python process (its own warm-up), `iters` timed calls.
double pytorch_round_ms(int cameras, int h, int w, int iters) {
  const std::string cmd = "/usr/bin/python3 " + std::string(AVALOHA_ACT_REFERENCE) +
                          " bench --cameras " + std::to_string(cameras) + " --height " +
                          std::to_string(h) + " --width " + std::to_string(w) + " --iters " +
                          std::to_string(iters) + " 2>&1";
  std::string out;
  if (FILE* f = popen(cmd.c_str(), "r")) {
    char buf[4096];
    while (fgets(buf, sizeof buf, f))
      out += buf;
    pclose(f);
  }
  try {
    return json::parse(out).at("ms_p50").get<double>();
  } catch (const std::exception&) {
    std::fprintf(stderr, "no PyTorch reference (python3-torch missing?): %s\n", out.c_str());
    return 0;
  }
}

double ours_round_ms(const ActPolicy& policy, const std::vector<float>& joints,
                     const std::vector<avaloha::hal::FrameView>& frames, int iters) {
  std::vector<double> t;
  for (int i = 0; i < iters; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto chunk = policy.predict_chunk(joints, frames);
    t.push_back(
        std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (chunk.empty()) std::abort();
  }
  return median(t);
}

struct Side {
  std::vector<double> rounds;
  json summary() const {
    return {{"median_ms", median(rounds)},
            {"min_ms", *std::min_element(rounds.begin(), rounds.end())},
            {"max_ms", *std::max_element(rounds.begin(), rounds.end())},
            {"rounds_ms", rounds}};
  }
};

}  // namespace

int main(int argc, char** argv) {
  int rounds = 4, iters = 3;
  std::string only, json_path;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_act: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--rounds") {
      rounds = std::max(1, std::atoi(next().c_str()));
    } else if (a == "--iters") {
      iters = std::max(1, std::atoi(next().c_str()));
    } else if (a == "--only") {
      only = next();
    } else if (a == "--json") {
      json_path = next();
    } else {
      std::fprintf(
          stderr, "usage: bench_act [--rounds R] [--iters K] [--only CAMERASxHxW] [--json FILE]\n");
      return 2;
    }
  }
  struct Shape {
    int cameras, h, w;
  };
  std::vector<Shape> shapes;
  for (const int h : {240, 480})
    for (const int cams : {1, 2, 4, 6})
      shapes.push_back({cams, h, h * 4 / 3});
  if (!only.empty()) {
    Shape s{};
    if (std::sscanf(only.c_str(), "%dx%dx%d", &s.cameras, &s.h, &s.w) != 3) {
      std::fprintf(stderr, "bench_act: --only CAMERASxHxW, e.g. 2x240x320\n");
      return 2;
    }
    shapes = {s};
  }
  ActPolicy::set_threads(2);
  std::printf(
      "ACT inference, LeRobot's model, 2 threads, %d interleaved rounds of %d calls each "
      "(plan, module, PyTorch eager)\n",
      rounds, iters);
  std::printf("%-4s %-8s %-22s %-22s %-22s %8s %8s\n", "cams", "image", "ours plan ms",
              "ours module ms", "PyTorch eager ms", "plan/ref", "mod/ref");
  json all = json::array();
  for (const auto& s : shapes) {
    ActConfig c;  // LeRobot's model
    c.chunk_size = c.n_action_steps = 50;
    for (int i = 0; i < s.cameras; ++i)
      c.cameras.push_back("cam" + std::to_string(i));
    c.image_height = s.h;
    c.image_width = s.w;
    NormStats st = NormStats::imagenet_images(c.cameras);
    st.state_mean.assign(21, 0.f);
    st.state_std.assign(21, 1.f);
    st.action_mean.assign(21, 0.f);
    st.action_std.assign(21, 1.f);
    auto plan = ActPolicy::create(c, st, 0);
    auto module = ActPolicy::create(c, st, 0);
    module.set_inference_plan(false);
    std::vector<std::vector<std::uint8_t>> imgs(
        s.cameras, std::vector<std::uint8_t>(static_cast<std::size_t>(s.h) * s.w * 3, 90));
    std::vector<avaloha::hal::FrameView> frames;
    for (auto& im : imgs)
      frames.push_back({im.data(), s.w, s.h, 0, 0});
    std::vector<float> joints(21, 0.f);
    plan.predict_chunk(joints, frames);  // warm-up: the plan is built, oneDNN picks its kernels
    module.predict_chunk(joints, frames);
    Side p, m, r;
    for (int k = 0; k < rounds; ++k) {
      p.rounds.push_back(ours_round_ms(plan, joints, frames, iters));
      m.rounds.push_back(ours_round_ms(module, joints, frames, iters));
      r.rounds.push_back(pytorch_round_ms(s.cameras, s.h, s.w, iters));
      std::fprintf(stderr, "  %dx%dx%d round %d/%d: plan %.1f, module %.1f, eager %.1f ms\n",
                   s.cameras, s.h, s.w, k + 1, rounds, p.rounds.back(), m.rounds.back(),
                   r.rounds.back());
    }
    auto cell = [](const Side& x) {
      char b[64];
      std::snprintf(b, sizeof b, "%.1f [%.1f-%.1f]", median(x.rounds),
                    *std::min_element(x.rounds.begin(), x.rounds.end()),
                    *std::max_element(x.rounds.begin(), x.rounds.end()));
      return std::string(b);
    };
    const double ref = median(r.rounds);
    char image[32];
    std::snprintf(image, sizeof image, "%dx%d", s.h, s.w);
    std::printf("%-4d %-8s %-22s %-22s %-22s %8.2f %8.2f\n", s.cameras, image, cell(p).c_str(),
                cell(m).c_str(), cell(r).c_str(), ref > 0 ? median(p.rounds) / ref : 0.0,
                ref > 0 ? median(m.rounds) / ref : 0.0);
    std::fflush(stdout);
    all.push_back({{"cameras", s.cameras},
                   {"height", s.h},
                   {"width", s.w},
                   {"plan", p.summary()},
                   {"module", m.summary()},
                   {"pytorch_eager", r.summary()},
                   {"plan_over_eager", ref > 0 ? median(p.rounds) / ref : 0.0},
                   {"module_over_eager", ref > 0 ? median(m.rounds) / ref : 0.0}});
  }
  std::printf(
      "(ratio = our median / PyTorch eager's median; below 1 is faster; [lowest-highest "
      "round])\n");
  if (!json_path.empty()) std::ofstream(json_path) << all.dump(2) << "\n";
  return 0;
}
