// Physics steps of each task scene against real time, and offscreen render time per camera and
// per six-camera frame set against the 40 ms control period. One GL backend per process (MuJoCo
// binds its GL loader once): AVALOHA_BENCH_GL=egl|osmesa.
#include <benchmark/benchmark.h>

#include <cstdlib>
#include <map>
#include <memory>

#include "ratio_reporter.hpp"
#include "sim/renderer.hpp"
#include "sim/world.hpp"

namespace {

using avaloha::sim::World;

std::vector<double> hold(const World& w) {
  std::vector<double> q(w.joint_count());
  w.joint_positions(q);
  q[6] = q[13] = 1.0;
  return q;
}

void BM_ControlStep(benchmark::State& state) {
  const auto& task = avaloha::sim::all_tasks()[static_cast<std::size_t>(state.range(0))];
  World w(task.name);
  w.reset(1);
  const auto q = hold(w);
  for (auto _ : state) {
    w.set_controls(q);
    if (w.step() != avaloha::sim::StepStatus::kOk) {
      state.SkipWithError(w.last_error().c_str());
      break;
    }
  }
  state.SetLabel(std::string(task.name) + ", 20 physics steps of 2 ms");
  state.counters["ref_real_time_ns"] = w.control_period() * 1e9;
  state.counters["contacts"] = w.data()->ncon;
}

avaloha::sim::GlBackend backend() {
  const char* env = std::getenv("AVALOHA_BENCH_GL");
  return avaloha::sim::parse_gl_backend(env ? env : "egl");
}

struct RenderRig {
  std::unique_ptr<World> world;
  std::unique_ptr<avaloha::sim::Renderer> renderer;
};

RenderRig& rig() {
  static RenderRig r = [] {
    RenderRig x;
    x.world = std::make_unique<World>("thread_needle");
    x.renderer = std::make_unique<avaloha::sim::Renderer>(x.world->model(), 640, 480, backend());
    return x;
  }();
  return r;
}

void BM_RenderCamera(benchmark::State& state) {
  auto& r = rig();
  const int w = static_cast<int>(state.range(0)), h = w * 3 / 4;
  r.renderer->set_size(w, h);
  std::vector<std::uint8_t> rgb(r.renderer->frame_bytes());
  for (auto _ : state)
    r.renderer->render(r.world->data(), "zed_cam_left", rgb);
  state.SetLabel(std::to_string(h) + "x" + std::to_string(w) + ", " +
                 avaloha::sim::gl_backend_name(r.renderer->backend()));
  state.counters["ref_control_period_ns"] = r.world->control_period() * 1e9;
}

void BM_RenderSixCameras(benchmark::State& state) {
  auto& r = rig();
  const int w = static_cast<int>(state.range(0)), h = w * 3 / 4;
  r.renderer->set_size(w, h);
  std::vector<std::uint8_t> rgb(r.renderer->frame_bytes());
  for (auto _ : state) {
    for (const auto& cam : r.world->camera_names())
      r.renderer->render(r.world->data(), cam, rgb);
  }
  state.SetLabel(std::to_string(h) + "x" + std::to_string(w) + " x 6, " +
                 avaloha::sim::gl_backend_name(r.renderer->backend()));
  state.counters["ref_control_period_ns"] = r.world->control_period() * 1e9;
}

}  // namespace

BENCHMARK(BM_ControlStep)->DenseRange(0, 4)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_RenderCamera)->Arg(320)->Arg(640)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_RenderSixCameras)->Arg(320)->Arg(640)->Unit(benchmark::kMillisecond)->UseRealTime();

AVALOHA_BENCHMARK_MAIN()
