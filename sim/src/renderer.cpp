#include "sim/renderer.hpp"

#include <EGL/egl.h>
#include <EGL/eglext.h>
#include <GL/osmesa.h>
#include <dlfcn.h>

#include <cstring>
#include <vector>

#include "sim/world.hpp"

namespace avaloha::sim {

// GL libraries are opened at run time, only the chosen one, with global symbols: MuJoCo's own
// loader then finds that library's GetProcAddress. Linking both would let them fight.
struct Renderer::Gl {
  void* lib = nullptr;
  // EGL
  EGLDisplay display = EGL_NO_DISPLAY;
  EGLContext egl_context = EGL_NO_CONTEXT;
  decltype(&eglTerminate) terminate = nullptr;
  decltype(&eglDestroyContext) destroy_context = nullptr;
  // OSMesa
  OSMesaContext osmesa = nullptr;
  decltype(&OSMesaDestroyContext) osmesa_destroy = nullptr;
  std::vector<unsigned char> osmesa_buffer;

  ~Gl() {
    if (egl_context != EGL_NO_CONTEXT && destroy_context) destroy_context(display, egl_context);
    if (display != EGL_NO_DISPLAY && terminate) terminate(display);
    if (osmesa && osmesa_destroy) osmesa_destroy(osmesa);
    // The library stays loaded: MuJoCo keeps function pointers into it.
  }
};

const char* gl_backend_name(GlBackend b) noexcept {
  switch (b) {
    case GlBackend::kAuto:
      return "auto";
    case GlBackend::kEgl:
      return "egl";
    case GlBackend::kOsmesa:
      return "osmesa";
  }
  return "?";
}

GlBackend parse_gl_backend(std::string_view s) {
  if (s == "auto") return GlBackend::kAuto;
  if (s == "egl") return GlBackend::kEgl;
  if (s == "osmesa") return GlBackend::kOsmesa;
  throw SimError("unknown GL backend '" + std::string(s) + "' (auto, egl, osmesa)");
}

namespace {

template <class F>
F sym(void* lib, const char* name) {
  return reinterpret_cast<F>(dlsym(lib, name));
}

// EGL on Mesa's surfaceless platform: no display server, no GPU needed (llvmpipe).
std::string make_egl(Renderer::Gl& gl) {
  // Local first: if EGL fails, MuJoCo's loader must not find its symbols next to OSMesa's.
  gl.lib = dlopen("libEGL.so.1", RTLD_NOW | RTLD_LOCAL);
  if (!gl.lib) return "libEGL.so.1 not found (apt install libegl1 libegl-mesa0)";
  auto get_proc = sym<decltype(&eglGetProcAddress)>(gl.lib, "eglGetProcAddress");
  auto initialize = sym<decltype(&eglInitialize)>(gl.lib, "eglInitialize");
  auto choose = sym<decltype(&eglChooseConfig)>(gl.lib, "eglChooseConfig");
  auto bind = sym<decltype(&eglBindAPI)>(gl.lib, "eglBindAPI");
  auto create = sym<decltype(&eglCreateContext)>(gl.lib, "eglCreateContext");
  auto make_current = sym<decltype(&eglMakeCurrent)>(gl.lib, "eglMakeCurrent");
  gl.terminate = sym<decltype(&eglTerminate)>(gl.lib, "eglTerminate");
  gl.destroy_context = sym<decltype(&eglDestroyContext)>(gl.lib, "eglDestroyContext");
  if (!get_proc || !initialize || !choose || !bind || !create || !make_current) {
    return "libEGL lacks core functions";
  }
  auto platform_display =
      reinterpret_cast<PFNEGLGETPLATFORMDISPLAYEXTPROC>(get_proc("eglGetPlatformDisplayEXT"));
  if (!platform_display) return "EGL has no eglGetPlatformDisplayEXT";
  gl.display = platform_display(EGL_PLATFORM_SURFACELESS_MESA, EGL_DEFAULT_DISPLAY, nullptr);
  EGLint major = 0, minor = 0;
  if (gl.display == EGL_NO_DISPLAY || !initialize(gl.display, &major, &minor)) {
    return "EGL surfaceless display did not initialise";
  }
  // Surfaceless has no window configs; ask for pbuffer-capable ones.
  const EGLint attrs[] = {EGL_SURFACE_TYPE,
                          EGL_PBUFFER_BIT,
                          EGL_RED_SIZE,
                          8,
                          EGL_GREEN_SIZE,
                          8,
                          EGL_BLUE_SIZE,
                          8,
                          EGL_ALPHA_SIZE,
                          8,
                          EGL_DEPTH_SIZE,
                          24,
                          EGL_RENDERABLE_TYPE,
                          EGL_OPENGL_BIT,
                          EGL_NONE};
  EGLConfig config;
  EGLint n = 0;
  if (!choose(gl.display, attrs, &config, 1, &n) || n < 1) return "no EGL config with OpenGL";
  if (!bind(EGL_OPENGL_API)) return "EGL cannot bind desktop OpenGL";
  gl.egl_context = create(gl.display, config, EGL_NO_CONTEXT, nullptr);
  if (gl.egl_context == EGL_NO_CONTEXT) return "EGL context creation failed";
  if (!make_current(gl.display, EGL_NO_SURFACE, EGL_NO_SURFACE, gl.egl_context)) {
    return "EGL make-current failed";
  }
  // It works: make its symbols global so MuJoCo's loader uses eglGetProcAddress.
  dlopen("libEGL.so.1", RTLD_NOW | RTLD_NOLOAD | RTLD_GLOBAL);
  return "";
}

std::string make_osmesa(Renderer::Gl& gl, int width, int height) {
  gl.lib = dlopen("libOSMesa.so.8", RTLD_NOW | RTLD_GLOBAL);
  if (!gl.lib) return "libOSMesa.so.8 not found (apt install libosmesa6)";
  auto create = sym<decltype(&OSMesaCreateContextExt)>(gl.lib, "OSMesaCreateContextExt");
  auto make_current = sym<decltype(&OSMesaMakeCurrent)>(gl.lib, "OSMesaMakeCurrent");
  gl.osmesa_destroy = sym<decltype(&OSMesaDestroyContext)>(gl.lib, "OSMesaDestroyContext");
  if (!create || !make_current) return "libOSMesa lacks core functions";
  gl.osmesa = create(OSMESA_RGBA, 24, 8, 0, nullptr);
  if (!gl.osmesa) return "OSMesa context creation failed";
  gl.osmesa_buffer.resize(static_cast<std::size_t>(width) * height * 4);
  if (!make_current(gl.osmesa, gl.osmesa_buffer.data(), 0x1401 /* GL_UNSIGNED_BYTE */, width,
                    height)) {
    return "OSMesa make-current failed";
  }
  return "";
}

}  // namespace

Renderer::Renderer(const mjModel* model, int width, int height, GlBackend backend)
    : model_(model),
      width_(width),
      height_(height),
      backend_(backend),
      gl_(std::make_unique<Gl>()) {
  if (width <= 0 || height <= 0 || width > model->vis.global.offwidth ||
      height > model->vis.global.offheight) {
    throw SimError("render size " + std::to_string(height) + "x" + std::to_string(width) +
                   " does not fit the offscreen buffer " +
                   std::to_string(model->vis.global.offheight) + "x" +
                   std::to_string(model->vis.global.offwidth));
  }
  std::string why;
  if (backend == GlBackend::kAuto || backend == GlBackend::kEgl) {
    why = make_egl(*gl_);
    backend_ = GlBackend::kEgl;
    if (!why.empty() && backend == GlBackend::kAuto) {
      gl_ = std::make_unique<Gl>();
      const std::string egl_why = why;
      why = make_osmesa(*gl_, model->vis.global.offwidth, model->vis.global.offheight);
      backend_ = GlBackend::kOsmesa;
      if (!why.empty()) why = "EGL: " + egl_why + "; OSMesa: " + why;
    }
  } else {
    why = make_osmesa(*gl_, model->vis.global.offwidth, model->vis.global.offheight);
  }
  if (!why.empty()) throw SimError("no offscreen OpenGL: " + why);

  install_mujoco_handlers();
  mjv_defaultScene(&scene_);
  mjr_defaultContext(&context_);
  mjv_defaultOption(&option_);
  mjv_defaultCamera(&camera_);
  mjv_makeScene(model, &scene_, 2000);
  mjr_makeContext(model, &context_, mjFONTSCALE_100);
  mjr_setBuffer(mjFB_OFFSCREEN, &context_);
  if (context_.currentBuffer != mjFB_OFFSCREEN) {
    throw SimError(std::string("the ") + gl_backend_name(backend_) +
                   " context has no offscreen framebuffer");
  }
  // Shadows off: 4x cheaper on a software rasteriser, and the scene is lit from above anyway.
  scene_.flags[mjRND_SHADOW] = 0;
  scene_.flags[mjRND_SKYBOX] = 0;
  flip_ = std::make_unique<std::uint8_t[]>(frame_bytes());
}

Renderer::~Renderer() {
  mjr_freeContext(&context_);
  mjv_freeScene(&scene_);
}

void Renderer::set_size(int width, int height) {
  if (width <= 0 || height <= 0 || width > model_->vis.global.offwidth ||
      height > model_->vis.global.offheight) {
    throw SimError("render size does not fit the offscreen buffer");
  }
  width_ = width;
  height_ = height;
  flip_ = std::make_unique<std::uint8_t[]>(frame_bytes());
}

void Renderer::render(const mjData* data, std::string_view camera, std::span<std::uint8_t> rgb) {
  const int id = mj_name2id(model_, mjOBJ_CAMERA, std::string(camera).c_str());
  if (id < 0) throw SimError("the model has no camera '" + std::string(camera) + "'");
  render(data, id, rgb);
}

void Renderer::render(const mjData* data, int camera_id, std::span<std::uint8_t> rgb) {
  if (rgb.size() < frame_bytes()) throw SimError("frame buffer too small for the render size");
  camera_.type = mjCAMERA_FIXED;
  camera_.fixedcamid = camera_id;
  // mjv_updateScene takes mjData* but only reads it.
  mjv_updateScene(model_, const_cast<mjData*>(data), &option_, nullptr, &camera_, mjCAT_ALL,
                  &scene_);
  const mjrRect viewport{0, 0, width_, height_};
  mjr_render(viewport, &scene_, &context_);
  mjr_readPixels(flip_.get(), nullptr, viewport, &context_);
  // GL's origin is the bottom row.
  const std::size_t row = static_cast<std::size_t>(width_) * 3;
  for (int y = 0; y < height_; ++y) {
    std::memcpy(rgb.data() + static_cast<std::size_t>(y) * row,
                flip_.get() + static_cast<std::size_t>(height_ - 1 - y) * row, row);
  }
}

}  // namespace avaloha::sim
