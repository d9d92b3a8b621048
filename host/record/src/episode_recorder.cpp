// The HDF5 episode writer (HDF5 C API): extendible chunked datasets, one row per tick.
#include "host/episode_recorder.hpp"

#include <fcntl.h>
#include <hdf5.h>
#include <openssl/evp.h>
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <stdexcept>

#include "digest_hex.hpp"

#ifndef AVALOHA_CODE_VERSION
#define AVALOHA_CODE_VERSION "unknown"
#endif

namespace avaloha::host {

namespace {

// Strings of a fixed size, not variable-length ones: a variable-length string lives in the
// file's global heap, which has no checksum, and HDF5 copies a damaged heap object's length
// unchecked (a flipped byte crashed the reader in H5HG_read). A fixed-size string sits in the
// attribute itself, inside the object header the latest format checksums.
hid_t fixed_string_type(std::size_t size) {
  const hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, std::max<std::size_t>(1, size));
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  H5Tset_cset(t, H5T_CSET_UTF8);
  return t;
}

bool write_string_attr(hid_t obj, const char* name, const std::string& value) {
  const hid_t t = fixed_string_type(value.size());
  const hid_t sp = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(obj, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
  std::string buf = value;
  buf.resize(std::max<std::size_t>(1, value.size()), '\0');
  const bool ok = a >= 0 && H5Awrite(a, t, buf.data()) >= 0;
  if (a >= 0) H5Aclose(a);
  H5Sclose(sp);
  H5Tclose(t);
  return ok;
}

bool write_strings_attr(hid_t obj, const char* name, const std::vector<std::string>& values) {
  std::size_t width = 1;
  for (const auto& v : values)
    width = std::max(width, v.size());
  const hid_t t = fixed_string_type(width);
  const hsize_t n = values.size();
  const hid_t sp = H5Screate_simple(1, &n, nullptr);
  const hid_t a = H5Acreate2(obj, name, t, sp, H5P_DEFAULT, H5P_DEFAULT);
  std::string buf(values.size() * width, '\0');
  for (std::size_t i = 0; i < values.size(); ++i)
    buf.replace(i * width, values[i].size(), values[i]);
  const bool ok = a >= 0 && (values.empty() || H5Awrite(a, t, buf.data()) >= 0);
  if (a >= 0) H5Aclose(a);
  H5Sclose(sp);
  H5Tclose(t);
  return ok;
}

template <class T>
bool write_number_attr(hid_t obj, const char* name, hid_t type, T value) {
  const hid_t sp = H5Screate(H5S_SCALAR);
  const hid_t a = H5Acreate2(obj, name, type, sp, H5P_DEFAULT, H5P_DEFAULT);
  const bool ok = a >= 0 && H5Awrite(a, type, &value) >= 0;
  if (a >= 0) H5Aclose(a);
  H5Sclose(sp);
  return ok;
}

// numpy's bool as h5py stores it: an int8 enum FALSE = 0, TRUE = 1.
bool write_bool_attr(hid_t obj, const char* name, bool value) {
  const hid_t t = H5Tenum_create(H5T_NATIVE_INT8);
  std::int8_t f = 0, tr = 1;
  H5Tenum_insert(t, "FALSE", &f);
  H5Tenum_insert(t, "TRUE", &tr);
  const std::int8_t v = value ? 1 : 0;
  const bool ok = write_number_attr(obj, name, t, v);
  H5Tclose(t);
  return ok;
}

std::int64_t MonotonicNow() noexcept {
  return hal::MonotonicClock().now_ns();
}

// The file stores little-endian float32 and uint8; the digests hash the rows as native bytes.
static_assert(std::endian::native == std::endian::little,
              "the digests assume a little-endian host");

}  // namespace

struct EpisodeRecorder::Digests {
  std::vector<EVP_MD_CTX*> ctx;  // one per dataset, in File's order
  std::vector<float> row;        // one row converted to what is stored (no allocation per tick)
  explicit Digests(std::size_t n, std::size_t width) : row(width) {
    for (std::size_t i = 0; i < n; ++i) {
      ctx.push_back(EVP_MD_CTX_new());
      if (!ctx.back() || EVP_DigestInit_ex(ctx.back(), EVP_sha256(), nullptr) != 1)
        throw std::runtime_error("OpenSSL has no SHA-256");
    }
  }
  ~Digests() {
    for (EVP_MD_CTX* c : ctx)
      EVP_MD_CTX_free(c);
  }
  Digests(const Digests&) = delete;
  Digests& operator=(const Digests&) = delete;
  // Converts n doubles to the float32 the file holds (the cast HDF5 would make).
  const float* to_stored(const double* v, std::size_t n) noexcept {
    for (std::size_t i = 0; i < n; ++i)
      row[i] = static_cast<float>(v[i]);
    return row.data();
  }
  void add(std::size_t i, const void* data, std::size_t bytes) noexcept {
    EVP_DigestUpdate(ctx[i], data, bytes);
  }
  std::string hex(std::size_t i) { return detail::finish_hex(ctx[i]); }
};

struct EpisodeRecorder::Slot {
  TickRecord numbers;  // frames span left empty
  std::vector<std::vector<std::uint8_t>> frames;
  std::vector<std::vector<double>> extras;
};

struct EpisodeRecorder::File {
  hid_t file = -1, observations = -1, images = -1;
  hid_t qpos = -1, qvel = -1, action = -1;
  hid_t marker = -1;  // kFlushedRowsDataset while SWMR writing
  std::vector<hid_t> cameras;
  std::vector<hid_t> extras;
  hsize_t rows = 0;
  int joints = 0;

  ~File() { close(); }
  void close() {
    for (hid_t& c : cameras)
      if (c >= 0) H5Dclose(std::exchange(c, -1));
    for (hid_t& c : extras)
      if (c >= 0) H5Dclose(std::exchange(c, -1));
    for (hid_t* d : {&qpos, &qvel, &action, &marker})
      if (*d >= 0) H5Dclose(std::exchange(*d, -1));
    for (hid_t* g : {&images, &observations})
      if (*g >= 0) H5Gclose(std::exchange(*g, -1));
    if (file >= 0) H5Fclose(std::exchange(file, -1));
  }

  static hid_t create(hid_t parent, const char* name, hid_t file_type, int rank,
                      const hsize_t* row_dims, const hsize_t* chunk, int gzip,
                      bool direct = false) {
    hsize_t dims[4] = {0, 0, 0, 0}, maxdims[4] = {H5S_UNLIMITED, 0, 0, 0};
    for (int i = 1; i < rank; ++i)
      dims[i] = maxdims[i] = row_dims[i - 1];
    const hid_t sp = H5Screate_simple(rank, dims, maxdims);
    const hid_t plist = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(plist, rank, chunk);
    if (gzip > 0) H5Pset_deflate(plist, static_cast<unsigned>(gzip));
    // A frame is one whole chunk written once: no chunk cache, so nothing of it waits in memory
    // for the close (where a full disk would fail it).
    const hid_t access = H5Pcreate(H5P_DATASET_ACCESS);
    if (direct) H5Pset_chunk_cache(access, 0, 0, 1.0);
    // The small per-tick rows go through a chunk cache of one chunk; flush() writes it out.
    const hid_t d = H5Dcreate2(parent, name, file_type, sp, H5P_DEFAULT, plist, access);
    H5Pclose(access);
    H5Pclose(plist);
    H5Sclose(sp);
    return d;
  }

  // Appends one row (all dims after the first) from `data` of memory type `mem_type`.
  static bool append(hid_t d, hsize_t row, int rank, const hsize_t* row_dims, hid_t mem_type,
                     const void* data) {
    hsize_t size[4] = {row + 1, 0, 0, 0}, start[4] = {row, 0, 0, 0}, count[4] = {1, 0, 0, 0};
    for (int i = 1; i < rank; ++i)
      size[i] = count[i] = row_dims[i - 1];
    if (H5Dset_extent(d, size) < 0) return false;
    const hid_t fs = H5Dget_space(d);
    H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, nullptr, count, nullptr);
    const hid_t ms = H5Screate_simple(rank, count, nullptr);
    const bool ok = H5Dwrite(d, mem_type, ms, fs, H5P_DEFAULT, data) >= 0;
    H5Sclose(ms);
    H5Sclose(fs);
    return ok;
  }
};

std::string next_numbered_path(const std::string& pattern) {
  const auto at = pattern.find("{n}");
  if (at == std::string::npos) return pattern;
  for (int n = 0;; ++n) {
    std::string p = pattern;
    p.replace(at, 3, std::to_string(n));
    std::error_code ec;
    if (!std::filesystem::exists(p, ec) && !std::filesystem::exists(p + ".partial", ec)) return p;
  }
}

const char* EpisodeRecorder::code_version() noexcept {
  return AVALOHA_CODE_VERSION;
}

EpisodeRecorder::EpisodeRecorder(EpisodeInfo info)
    : info_(std::move(info)), cursor_(static_cast<std::uint64_t>(std::max(2, info_.queue_ticks))) {
  namespace fs = std::filesystem;
  auto fail = [&](const std::string& why) {
    return std::runtime_error("episode " + info_.path + ": " + why);
  };
  if (info_.path.empty()) throw fail("no path given");
  std::error_code ec;
  if (fs::exists(info_.path, ec))
    throw fail(
        "already exists; a recorded episode is never overwritten: choose another name "
        "or move it away");
  if (info_.joint_names.empty()) throw fail("no joints to record");
  if (info_.joint_names.size() > static_cast<std::size_t>(kMaxJoints))
    throw fail("more joints than the loop carries");
  std::vector<std::string> camera_names;
  for (const auto& c : info_.cameras) {
    if (c.width <= 0 || c.height <= 0)
      throw fail("camera " + c.name + " needs a width and a height");
    camera_names.push_back(c.name);
  }
  if (info_.compression < 0 || info_.compression > 9) throw fail("compression must be 0..9");
  const auto parent = fs::path(info_.path).parent_path();
  if (!parent.empty()) fs::create_directories(parent, ec);
  // Laid out under a name of its own and renamed once SWMR writing has started: a `.partial`
  // is always a file a recovery can open (a kill during the layout leaves only `.creating`).
  const std::string partial_name = info_.path + ".partial";
  partial_ = info_.path + ".creating";

  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors come back as return codes
  // A file size limit (ulimit -f) must fail a write with EFBIG, which ends recording as a full
  // disk does, rather than kill the process with SIGXFSZ and lose the episode.
  ::signal(SIGXFSZ, SIG_IGN);
  file_ = std::make_unique<File>();
  File& f = *file_;
  f.joints = static_cast<int>(info_.joint_names.size());
  // The newest format, which single-writer / multi-reader (SWMR) writing needs: the file on disk
  // is then consistent at every moment, so a process killed mid-episode leaves a file that
  // opens (with SWMR read) and holds every row up to the last flush (recover_episode).
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
  f.file = H5Fcreate(partial_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, fapl);
  H5Pclose(fapl);
  if (f.file < 0) throw fail("cannot create " + partial_ + " (is the folder writable?)");
  f.observations = H5Gcreate2(f.file, "observations", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  f.images = H5Gcreate2(f.observations, "images", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const hsize_t n = static_cast<hsize_t>(f.joints);
  const hsize_t chunk[2] = {64, n};
  f.qpos = File::create(f.observations, "qpos", H5T_IEEE_F32LE, 2, &n, chunk, 0);
  f.qvel = File::create(f.observations, "qvel", H5T_IEEE_F32LE, 2, &n, chunk, 0);
  f.action = File::create(f.file, "action", H5T_IEEE_F32LE, 2, &n, chunk, 0);
  for (const auto& c : info_.cameras) {
    const hsize_t img[3] = {static_cast<hsize_t>(c.height), static_cast<hsize_t>(c.width), 3};
    const hsize_t img_chunk[4] = {1, img[0], img[1], 3};
    f.cameras.push_back(File::create(f.images, c.name.c_str(), H5T_STD_U8LE, 4, img, img_chunk,
                                     info_.compression, true));
  }
  for (const auto& [name, width] : info_.extras) {
    const hsize_t w = static_cast<hsize_t>(std::max(1, width));
    const hsize_t ch[2] = {64, w};
    // "/name": at the file's root, beside /action (the policy's proposals); else an observation.
    const bool root = !name.empty() && name[0] == '/';
    f.extras.push_back(File::create(root ? f.file : f.observations,
                                    root ? name.c_str() + 1 : name.c_str(), H5T_IEEE_F32LE, 2, &w,
                                    ch, 0));
  }
  bool ok = f.observations >= 0 && f.images >= 0 && f.qpos >= 0 && f.qvel >= 0 && f.action >= 0;
  for (hid_t c : f.cameras)
    ok = ok && c >= 0;
  for (hid_t c : f.extras)
    ok = ok && c >= 0;
  ok = ok && write_bool_attr(f.file, "sim", info_.sim) &&
       write_number_attr(f.file, "fps", H5T_NATIVE_DOUBLE, info_.fps) &&
       write_string_attr(f.file, "task", info_.task) &&
       write_number_attr(f.file, "seed", H5T_NATIVE_UINT64, info_.seed) &&
       write_string_attr(f.file, "backend", info_.backend) &&
       write_string_attr(f.file, "code_version", code_version()) &&
       write_strings_attr(f.file, "camera_names", camera_names) &&
       write_strings_attr(f.file, "joint_names", info_.joint_names);
  if (!ok) {
    file_.reset();
    std::filesystem::remove(partial_, ec);
    throw fail("cannot lay out the HDF5 file (disk full? camera name not a valid HDF5 name?)");
  }

  // The reserve: a tick (uncompressed, plus what gzip can add to data it cannot shrink) and 1 MiB
  // for the metadata written at the close. A tick's writes use at most the first part.
  std::int64_t tick_bytes = 3 * 4 * static_cast<std::int64_t>(f.joints);
  for (const auto& c : info_.cameras)
    tick_bytes += 3 * static_cast<std::int64_t>(c.width) * c.height;
  for (const auto& e : info_.extras)
    tick_bytes += 4 * static_cast<std::int64_t>(std::max(1, e.second));
  reserve_bytes_ = (1 << 20) + tick_bytes + tick_bytes / 64 + (64 << 10);
  // How many rows the last flush point holds: advanced only after that flush has completed, so
  // a recovery never trusts a row a killed flush may have left half written.
  if (info_.durable) {
    const hsize_t one = 1;
    const hid_t sp = H5Screate_simple(1, &one, nullptr);
    f.marker = H5Dcreate2(f.file, kFlushedRowsDataset, H5T_STD_I64LE, sp, H5P_DEFAULT, H5P_DEFAULT,
                          H5P_DEFAULT);
    H5Sclose(sp);
    const std::int64_t zero = 0;
    if (f.marker < 0 ||
        H5Dwrite(f.marker, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, &zero) < 0 ||
        H5Fflush(f.file, H5F_SCOPE_LOCAL) < 0) {
      file_.reset();
      std::filesystem::remove(partial_, ec);
      throw fail("cannot lay out the HDF5 file (disk full?)");
    }
  }
  // Groups are closed before SWMR writing starts (it takes open datasets only); the layout is
  // complete, so the file is flushed whole once before the first row.
  for (hid_t* g : {&f.images, &f.observations})
    H5Gclose(std::exchange(*g, -1));
  if (info_.durable && H5Fstart_swmr_write(f.file) < 0) {
    file_.reset();
    std::filesystem::remove(partial_, ec);
    throw fail("cannot start crash-safe (SWMR) writing of " + partial_);
  }
  if (::rename(partial_.c_str(), partial_name.c_str()) != 0) {
    file_.reset();
    std::filesystem::remove(partial_, ec);
    throw fail("cannot name " + partial_name + ": " + std::strerror(errno));
  }
  partial_ = partial_name;
  int* handle = nullptr;
  if (H5Fget_vfd_handle(f.file, H5P_DEFAULT, reinterpret_cast<void**>(&handle)) >= 0 && handle)
    fd_ = *handle;
  sync_fd_ = fd_;
  if (std::string why; !keep_reserve(why)) {
    file_.reset();
    std::filesystem::remove(partial_, ec);
    throw fail(why);
  }

  slots_.reserve(static_cast<std::size_t>(std::max(2, info_.queue_ticks)));
  for (int i = 0; i < std::max(2, info_.queue_ticks); ++i) {
    auto s = std::make_unique<Slot>();
    for (const auto& c : info_.cameras)
      s->frames.emplace_back(static_cast<std::size_t>(c.width) * c.height * 3, 0);
    for (const auto& e : info_.extras)
      s->extras.emplace_back(static_cast<std::size_t>(std::max(1, e.second)), 0.0);
    slots_.push_back(std::move(s));
  }
  for (const auto& e : info_.extras)
    extra_staging_.emplace_back(static_cast<std::size_t>(std::max(1, e.second)), 0.0);
  std::size_t widest = static_cast<std::size_t>(f.joints);
  for (const auto& e : info_.extras)
    widest = std::max(widest, static_cast<std::size_t>(std::max(1, e.second)));
  digests_ = std::make_unique<Digests>(3 + f.extras.size() + f.cameras.size(), widest);
  writer_ = std::thread([this] { writer_main(); });
}

void EpisodeRecorder::stage_extra(std::size_t index, std::span<const double> row) noexcept {
  if (index >= extra_staging_.size()) return;
  auto& dst = extra_staging_[index];
  const std::size_t n = std::min(dst.size(), row.size());
  std::copy_n(row.begin(), n, dst.begin());
  std::fill(dst.begin() + static_cast<std::ptrdiff_t>(n), dst.end(), 0.0);
}

EpisodeRecorder::~EpisodeRecorder() {
  cursor_.close();
  if (writer_.joinable()) writer_.join();
  file_.reset();  // closes; an unfinished episode keeps its .partial name
  release_reserve();
}

// The blocks held past the end stay allocated after the close on most file systems: a truncate
// to the file's own size gives them back.
void EpisodeRecorder::release_reserve() noexcept {
  if (fd_ < 0) return;
  fd_ = -1;
  struct stat st {};
  if (::stat(partial_.c_str(), &st) == 0) (void)::truncate(partial_.c_str(), st.st_size);
}

void EpisodeRecorder::on_tick(const TickRecord& r) noexcept {
  if (finished_ || cursor_.closed()) return;
  const std::uint64_t t = cursor_.next();
  if (cursor_.full()) {
    bool freed = false;
    if (info_.wait_when_full) {
      const auto until =
          std::chrono::steady_clock::now() + std::chrono::nanoseconds(info_.wait_bound_ns);
      while (std::chrono::steady_clock::now() < until) {
        if (!cursor_.full()) {
          freed = true;
          break;
        }
        std::this_thread::sleep_for(std::chrono::microseconds(200));
      }
    }
    if (!freed) {
      dropped_.fetch_add(1, std::memory_order_relaxed);
      return;
    }
  }
  const std::int64_t c0 = MonotonicNow();
  Slot& s = *slots_[t % slots_.size()];
  s.numbers = r;
  s.numbers.frames = {};
  for (std::size_t c = 0; c < s.frames.size(); ++c) {
    const auto& want = info_.cameras[c];
    const bool fits = c < r.frames.size() && r.frames[c].rgb != nullptr &&
                      r.frames[c].width == want.width && r.frames[c].height == want.height;
    if (fits)
      std::memcpy(s.frames[c].data(), r.frames[c].rgb, s.frames[c].size());
    else
      std::memset(s.frames[c].data(), 0, s.frames[c].size());  // nothing delivered: black
  }
  for (std::size_t e = 0; e < s.extras.size(); ++e)
    std::copy(extra_staging_[e].begin(), extra_staging_[e].end(), s.extras[e].begin());
  copy_ns_.fetch_add(MonotonicNow() - c0, std::memory_order_relaxed);
  cursor_.publish();
}

void EpisodeRecorder::writer_main() {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // the error stack is per thread
  File& f = *file_;
  const auto flush_every_rows =
      static_cast<hsize_t>(std::max<std::int64_t>(1, std::llround(info_.flush_s * info_.fps)));
  const auto flush_every_ns = static_cast<std::int64_t>(info_.flush_s * 1e9);
  hsize_t flushed_rows = 0;
  std::int64_t flushed_at = MonotonicNow();
  const hsize_t n = static_cast<hsize_t>(f.joints);
  std::vector<std::array<hsize_t, 3>> img;
  for (const auto& c : info_.cameras)
    img.push_back({static_cast<hsize_t>(c.height), static_cast<hsize_t>(c.width), 3});
  std::uint64_t h = 0;
  while (cursor_.wait(h)) {
    Slot& s = *slots_[h % slots_.size()];
    if (!write_failed_.load()) {
      const std::int64_t w0 = MonotonicNow();
      Digests& dg = *digests_;
      // Each row is converted to the float32 the file holds, written, and hashed as written.
      std::size_t k = 0;
      auto numbers = [&](hid_t d, const double* v, hsize_t width) {
        const float* row = dg.to_stored(v, width);
        if (!File::append(d, f.rows, 2, &width, H5T_NATIVE_FLOAT, row)) return false;
        dg.add(k++, row, width * sizeof(float));
        return true;
      };
      // The episode's joints lead the loop's (leader arms come last and are not recorded: what
      // they command is the followers' action, as ALOHA records it).
      bool ok = s.numbers.joints >= f.joints && numbers(f.qpos, s.numbers.position.data(), n) &&
                numbers(f.qvel, s.numbers.velocity.data(), n) &&
                numbers(f.action, s.numbers.command.data(), n);
      for (std::size_t e = 0; ok && e < f.extras.size(); ++e)
        ok = numbers(f.extras[e], s.extras[e].data(), s.extras[e].size());
      for (std::size_t c = 0; ok && c < f.cameras.size(); ++c) {
        ok = File::append(f.cameras[c], f.rows, 4, img[c].data(), H5T_NATIVE_UINT8,
                          s.frames[c].data());
        if (ok) dg.add(k++, s.frames[c].data(), s.frames[c].size());
      }
      if (!ok) digests_valid_ = false;  // part of a row is in some digests: none is written
      write_ns_.fetch_add(MonotonicNow() - w0, std::memory_order_relaxed);
      if (ok) {
        ++f.rows;
        written_.fetch_add(1);
        if (std::string why; !keep_reserve(why)) {
          failure_ = why;
          write_failed_.store(true);
        } else if (info_.durable && (f.rows - flushed_rows >= flush_every_rows ||
                                     MonotonicNow() - flushed_at >= flush_every_ns)) {
          // A flush point: every row so far is in the file, in an order a reader (and so a
          // process killed after this) sees consistent. fdatasync puts it on the disk too.
          const std::int64_t f0 = MonotonicNow();
          const std::int64_t rows = static_cast<std::int64_t>(f.rows);
          if (H5Fflush(f.file, H5F_SCOPE_LOCAL) < 0 ||
              H5Dwrite(f.marker, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, &rows) < 0 ||
              H5Fflush(f.file, H5F_SCOPE_LOCAL) < 0) {
            failure_ = "flushing " + partial_ + " failed";
            write_failed_.store(true);
          } else {
            if (sync_fd_ >= 0) (void)::fdatasync(sync_fd_);
            flushed_rows = f.rows;
            flushed_at = MonotonicNow();
            flushes_.fetch_add(1, std::memory_order_relaxed);
            flushed_rows_.store(static_cast<std::int64_t>(f.rows), std::memory_order_relaxed);
          }
          flush_ns_.fetch_add(MonotonicNow() - f0, std::memory_order_relaxed);
        }
      } else {
        failure_ = "writing to " + partial_ + " failed";
        write_failed_.store(true);
      }
    }
    cursor_.release(h);
  }
}

// SWMR writing takes no new attributes or datasets: the file is closed (the close writes the
// last rows) and opened again as an ordinary file for the attributes, checksums and tables.
bool EpisodeRecorder::reopen_for_finish() {
  File& f = *file_;
  f.close();
  const hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
  f.file = H5Fopen(partial_.c_str(), H5F_ACC_RDWR, fapl);
  H5Pclose(fapl);
  if (f.file < 0) return false;
  // A finished episode needs no recovery marker.
  if (H5Ldelete(f.file, kFlushedRowsDataset, H5P_DEFAULT) < 0) return false;
  f.qpos = H5Dopen2(f.file, "observations/qpos", H5P_DEFAULT);
  f.qvel = H5Dopen2(f.file, "observations/qvel", H5P_DEFAULT);
  f.action = H5Dopen2(f.file, "action", H5P_DEFAULT);
  bool ok = f.qpos >= 0 && f.qvel >= 0 && f.action >= 0;
  for (std::size_t c = 0; c < f.cameras.size(); ++c) {
    f.cameras[c] =
        H5Dopen2(f.file, ("observations/images/" + info_.cameras[c].name).c_str(), H5P_DEFAULT);
    ok = ok && f.cameras[c] >= 0;
  }
  for (std::size_t e = 0; e < f.extras.size(); ++e) {
    const std::string& name = info_.extras[e].first;
    const std::string path =
        !name.empty() && name[0] == '/' ? name.substr(1) : "observations/" + name;
    f.extras[e] = H5Dopen2(f.file, path.c_str(), H5P_DEFAULT);
    ok = ok && f.extras[e] >= 0;
  }
  return ok;
}

void EpisodeRecorder::set_attribute(const std::string& name, const std::string& value) {
  text_attrs_.emplace_back(name, value);
}
void EpisodeRecorder::set_attribute(const std::string& name, double value) {
  number_attrs_.emplace_back(name, value);
}
void EpisodeRecorder::set_attribute(const std::string& name, std::int64_t value) {
  int_attrs_.emplace_back(name, value);
}

// Holds reserve_bytes_ allocated past the file's end (fallocate KEEP_SIZE: the size HDF5 sees is
// unchanged). Fails once the disk cannot give the next tick's worth: the part reserved before
// (more than 1 MiB) is still there for the close.
bool EpisodeRecorder::keep_reserve(std::string& why) noexcept {
  struct stat st {};
  if (::stat(partial_.c_str(), &st) != 0) return true;
  int err = 0;
  // A file size limit (ulimit -f) is a disk that ends at the limit: the same reserve below it.
  struct rlimit limit {};
  if (::getrlimit(RLIMIT_FSIZE, &limit) == 0 && limit.rlim_cur != RLIM_INFINITY &&
      static_cast<rlim_t>(st.st_size + reserve_bytes_) > limit.rlim_cur) {
    err = EFBIG;
  } else {
    if (fd_ < 0) return true;
    if (::fallocate(fd_, FALLOC_FL_KEEP_SIZE, st.st_size, reserve_bytes_) == 0) return true;
    if (errno == EOPNOTSUPP || errno == ENOSYS || errno == EINVAL) {
      fd_ = -1;  // this file system cannot reserve: record without (a full disk fails a write)
      return true;
    }
    err = errno;
  }
  try {
    const std::string need = std::to_string((reserve_bytes_ + (1 << 20) - 1) >> 20) + " MiB";
    if (err == EFBIG)
      why = "the file size limit (ulimit -f) is reached: recording needs " + need +
            " more room for " + partial_ + " (" + std::strerror(err) + ")";
    else if (err == ENOSPC || err == EDQUOT)
      why = "the disk is full: recording needs " + need + " free beside " + partial_ + " (" +
            std::strerror(err) + ")";
    else
      why = "space for the next tick cannot be kept beside " + partial_ + " (" +
            std::strerror(err) + ")";
  } catch (...) {
  }
  return false;
}

void EpisodeRecorder::discard() noexcept {
  if (finished_) return;
  finished_ = true;
  cursor_.close();
  if (writer_.joinable()) writer_.join();
  file_.reset();
  fd_ = -1;
  std::error_code ec;
  std::filesystem::remove(partial_, ec);
}

void EpisodeRecorder::add_table(const std::string& name, std::vector<std::string> columns,
                                std::vector<double> values) {
  if (columns.empty() || values.size() % columns.size() != 0)
    throw std::invalid_argument("episode table " + name + ": values do not fill whole rows");
  tables_.push_back(Table{name, std::move(columns), std::move(values)});
}

bool EpisodeRecorder::write_tables() {
  const hid_t file = file_->file;
  for (const Table& t : tables_) {
    // Parent groups first ("teleop/messages" -> /teleop).
    for (std::size_t at = t.name.find('/'); at != std::string::npos;
         at = t.name.find('/', at + 1)) {
      const std::string group = t.name.substr(0, at);
      if (H5Lexists(file, group.c_str(), H5P_DEFAULT) > 0) continue;
      const hid_t g = H5Gcreate2(file, group.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
      if (g < 0) return false;
      H5Gclose(g);
    }
    const hsize_t dims[2] = {t.values.size() / t.columns.size(), t.columns.size()};
    const hid_t sp = H5Screate_simple(2, dims, nullptr);
    const hid_t d =
        H5Dcreate2(file, t.name.c_str(), H5T_IEEE_F64LE, sp, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    H5Sclose(sp);
    if (d < 0) return false;
    bool ok = t.values.empty() ||
              H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, t.values.data()) >= 0;
    EVP_MD_CTX* ctx = EVP_MD_CTX_new();
    EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
    EVP_DigestUpdate(ctx, t.values.data(), t.values.size() * sizeof(double));
    const std::string hex = detail::finish_hex(ctx);
    EVP_MD_CTX_free(ctx);
    ok = ok && write_strings_attr(d, "columns", t.columns) && write_string_attr(d, "sha256", hex);
    H5Dclose(d);
    if (!ok) return false;
  }
  return true;
}

bool EpisodeRecorder::finish() {
  if (finished_) return error_.empty();
  finished_ = true;
  cursor_.close();
  if (writer_.joinable()) writer_.join();
  File& f = *file_;
  const bool stopped = write_failed_.load();
  if (info_.durable && !reopen_for_finish()) {
    error_ = "cannot finish " + partial_ +
             " (closing or reopening it failed; the rows written "
             "are in it: avaloha recover " +
             partial_ + ")";
    file_.reset();
    release_reserve();
    return false;
  }
  if (stopped) {
    // A failed append may have grown some datasets by a row: back to the rows written whole.
    const hsize_t n = static_cast<hsize_t>(f.joints);
    for (hid_t d : {f.qpos, f.qvel, f.action}) {
      const hsize_t size[2] = {f.rows, n};
      H5Dset_extent(d, size);
    }
    for (std::size_t e = 0; e < f.extras.size(); ++e) {
      const hsize_t size[2] = {f.rows, static_cast<hsize_t>(std::max(1, info_.extras[e].second))};
      H5Dset_extent(f.extras[e], size);
    }
    for (std::size_t c = 0; c < f.cameras.size(); ++c) {
      const hsize_t size[4] = {f.rows, static_cast<hsize_t>(info_.cameras[c].height),
                               static_cast<hsize_t>(info_.cameras[c].width), 3};
      H5Dset_extent(f.cameras[c], size);
    }
    text_attrs_.emplace_back("recording_stopped", failure_);
  }
  bool ok = true;
  if (digests_valid_) {
    std::vector<hid_t> datasets = {f.qpos, f.qvel, f.action};
    datasets.insert(datasets.end(), f.extras.begin(), f.extras.end());
    datasets.insert(datasets.end(), f.cameras.begin(), f.cameras.end());
    for (std::size_t i = 0; i < datasets.size(); ++i)
      ok = ok && write_string_attr(datasets[i], "sha256", digests_->hex(i));
  }
  ok = ok && write_tables();
  ok =
      ok &&
      write_number_attr(f.file, "num_ticks", H5T_NATIVE_INT64, static_cast<std::int64_t>(f.rows)) &&
      write_number_attr(f.file, "dropped_ticks", H5T_NATIVE_INT64, dropped_.load());
  for (const auto& [k, v] : text_attrs_)
    ok = ok && write_string_attr(f.file, k.c_str(), v);
  for (const auto& [k, v] : number_attrs_)
    ok = ok && write_number_attr(f.file, k.c_str(), H5T_NATIVE_DOUBLE, v);
  for (const auto& [k, v] : int_attrs_)
    ok = ok && write_number_attr(f.file, k.c_str(), H5T_NATIVE_INT64, v);
  ok = ok && H5Fflush(f.file, H5F_SCOPE_GLOBAL) >= 0;
  const auto rows = std::to_string(f.rows);
  file_.reset();
  release_reserve();
  if (stopped) {
    error_ = "recording stopped at tick " + rows + ": " + failure_ +
             (ok ? "; the " + rows + " ticks before it are a readable episode in " + partial_ +
                       " (rename it to use it)"
                 : "; " + partial_ + " could not be closed whole");
    return false;
  }
  if (!ok) {
    error_ = "cannot finish " + partial_ + " (attributes or flush failed)";
    return false;
  }
  // link() refuses to replace an existing file, unlike rename(): an episode is never overwritten.
  if (::link(partial_.c_str(), info_.path.c_str()) != 0) {
    error_ = "cannot name the episode " + info_.path + ": " + std::strerror(errno) +
             "; it is complete in " + partial_;
    return false;
  }
  ::unlink(partial_.c_str());
  return true;
}

}  // namespace avaloha::host
