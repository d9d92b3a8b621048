// Offscreen renderer for the simulation's cameras: owns its GL context (EGL surfaceless or OSMesa,
// chosen at run time), reads the physics state and never changes it.
#pragma once

#include <mujoco/mujoco.h>

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <string_view>

namespace avaloha::sim {

enum class GlBackend : std::uint8_t { kAuto, kEgl, kOsmesa };
const char* gl_backend_name(GlBackend b) noexcept;
GlBackend parse_gl_backend(std::string_view s);  // "auto" | "egl" | "osmesa"; throws SimError

class Renderer {
 public:
  // Creates the GL context (kAuto: EGL, then OSMesa) and MuJoCo's render context for `model`.
  // width x height must fit the model's offscreen buffer (1280 x 960). Throws SimError.
  Renderer(const mjModel* model, int width, int height, GlBackend backend = GlBackend::kAuto);
  ~Renderer();
  Renderer(const Renderer&) = delete;
  Renderer& operator=(const Renderer&) = delete;

  // RGB, rows top to bottom, width*height*3 bytes. Call from the thread that made the renderer.
  void render(const mjData* data, int camera_id, std::span<std::uint8_t> rgb);
  void render(const mjData* data, std::string_view camera, std::span<std::uint8_t> rgb);
  void set_size(int width, int height);  // throws SimError beyond the offscreen buffer

  int width() const noexcept { return width_; }
  int height() const noexcept { return height_; }
  std::size_t frame_bytes() const noexcept {
    return static_cast<std::size_t>(width_ * height_ * 3);
  }
  GlBackend backend() const noexcept { return backend_; }

  struct Gl;  // the GL library and context (defined in renderer.cpp)

 private:
  const mjModel* model_;
  int width_, height_;
  GlBackend backend_;
  std::unique_ptr<Gl> gl_;
  mjvScene scene_;
  mjrContext context_;
  mjvOption option_;
  mjvCamera camera_;
  std::unique_ptr<std::uint8_t[]> flip_;
};

}  // namespace avaloha::sim
