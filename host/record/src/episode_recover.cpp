// Recovery of a recording that never finished (killed, out of memory, a crash): the rows up to
// its last flush point, copied into an episode marked as cut, with checksums computed afresh.
#include <hdf5.h>
#include <openssl/evp.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <stdexcept>
#include <string>
#include <vector>

#include "digest_hex.hpp"
#include "host/episode_recorder.hpp"

namespace avaloha::host {

namespace {

namespace fs = std::filesystem;

// Closes an HDF5 id of any kind when it goes out of scope.
struct Id {
  hid_t id = -1;
  explicit Id(hid_t i = -1) : id(i) {}
  Id(const Id&) = delete;
  Id& operator=(const Id&) = delete;
  ~Id() {
    if (id >= 0) H5Idec_ref(id);
  }
  operator hid_t() const { return id; }
  bool ok() const { return id >= 0; }
};

// The per-tick datasets of an episode: action (policy_action), observations/<2-D rows>,
// observations/images/*.
std::vector<std::string> tick_datasets(hid_t file) {
  std::vector<std::string> out;
  // The root's per-tick rows: the action, and the policy's proposals of a shared-control run.
  for (const char* root : {"action", "policy_action"})
    if (H5Lexists(file, root, H5P_DEFAULT) > 0) out.push_back(root);
  for (const std::string group : {"observations", "observations/images"}) {
    if (H5Lexists(file, group.c_str(), H5P_DEFAULT) <= 0) continue;
    const Id g(H5Gopen2(file, group.c_str(), H5P_DEFAULT));
    H5G_info_t info{};
    if (!g.ok() || H5Gget_info(g, &info) < 0) continue;
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      char name[256] = {};
      if (H5Lget_name_by_idx(g, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name,
                             H5P_DEFAULT) <= 0)
        continue;
      H5O_info_t oi{};
      if (H5Oget_info_by_name(g, name, &oi, H5P_DEFAULT) < 0 || oi.type != H5O_TYPE_DATASET)
        continue;
      out.push_back(group + "/" + name);
    }
  }
  return out;
}

hsize_t rows_of(hid_t file, const std::string& path) {
  const Id d(H5Dopen2(file, path.c_str(), H5P_DEFAULT));
  const Id sp(d.ok() ? H5Dget_space(d) : -1);
  hsize_t dims[8] = {};
  if (!sp.ok() || H5Sget_simple_extent_ndims(sp) < 1 || H5Sget_simple_extent_ndims(sp) > 8)
    return 0;
  H5Sget_simple_extent_dims(sp, dims, nullptr);
  return dims[0];
}

herr_t copy_attribute(hid_t src, const char* name, const H5A_info_t*, void* dst_ptr) {
  const hid_t dst = *static_cast<hid_t*>(dst_ptr);
  const Id a(H5Aopen(src, name, H5P_DEFAULT));
  const Id type(a.ok() ? H5Aget_type(a) : -1), space(a.ok() ? H5Aget_space(a) : -1);
  if (!type.ok() || !space.ok()) return -1;
  const hssize_t n = std::max<hssize_t>(1, H5Sget_simple_extent_npoints(space));
  std::vector<unsigned char> buf(static_cast<std::size_t>(n) * H5Tget_size(type));
  if (H5Aread(a, type, buf.data()) < 0) return -1;
  const Id b(H5Acreate2(dst, name, type, space, H5P_DEFAULT, H5P_DEFAULT));
  const bool ok = b.ok() && H5Awrite(b, type, buf.data()) >= 0;
  if (H5Tdetect_class(type, H5T_VLEN) > 0 || H5Tis_variable_str(type) > 0)
    H5Dvlen_reclaim(type, space, H5P_DEFAULT, buf.data());
  return ok ? 0 : -1;
}

bool write_text(hid_t obj, const char* name, const std::string& value) {
  // Fixed-size, as the recorder writes them (episode_recorder.cpp says why).
  const Id t(H5Tcopy(H5T_C_S1));
  H5Tset_size(t, std::max<std::size_t>(1, value.size()));
  H5Tset_strpad(t, H5T_STR_NULLPAD);
  H5Tset_cset(t, H5T_CSET_UTF8);
  const Id sp(H5Screate(H5S_SCALAR));
  if (H5Aexists(obj, name) > 0) H5Adelete(obj, name);
  const Id a(H5Acreate2(obj, name, t, sp, H5P_DEFAULT, H5P_DEFAULT));
  std::string buf = value;
  buf.resize(std::max<std::size_t>(1, value.size()), '\0');
  return a.ok() && H5Awrite(a, t, buf.data()) >= 0;
}

// Cuts a copied dataset to `rows` and hashes its rows as stored (the recorder's "sha256").
bool cut_and_hash(hid_t file, const std::string& path, hsize_t rows) {
  const Id d(H5Dopen2(file, path.c_str(), H5P_DEFAULT));
  if (!d.ok()) return false;
  Id sp(H5Dget_space(d));
  const int rank = H5Sget_simple_extent_ndims(sp);
  if (rank < 1 || rank > 4) return false;
  hsize_t dims[4] = {};
  H5Sget_simple_extent_dims(sp, dims, nullptr);
  dims[0] = rows;
  if (H5Dset_extent(d, dims) < 0) return false;
  const Id type(H5Dget_type(d));
  const bool is_float = H5Tget_class(type) == H5T_FLOAT;
  const hid_t mem = is_float ? H5T_NATIVE_FLOAT : H5T_NATIVE_UINT8;
  hsize_t row_values = 1;
  for (int i = 1; i < rank; ++i)
    row_values *= dims[i];
  std::vector<unsigned char> row(row_values * (is_float ? sizeof(float) : 1));
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  const Id fs_(H5Dget_space(d));
  hsize_t start[4] = {}, count[4] = {1, dims[1], dims[2], dims[3]};
  const Id ms(H5Screate_simple(rank, count, nullptr));
  bool ok = true;
  for (hsize_t r = 0; ok && r < rows; ++r) {
    start[0] = r;
    ok = H5Sselect_hyperslab(fs_, H5S_SELECT_SET, start, nullptr, count, nullptr) >= 0 &&
         H5Dread(d, mem, ms, fs_, H5P_DEFAULT, row.data()) >= 0;
    if (ok) EVP_DigestUpdate(ctx, row.data(), row.size());
  }
  const std::string hex = detail::finish_hex(ctx);
  EVP_MD_CTX_free(ctx);
  return ok && write_text(d, "sha256", hex);
}

}  // namespace

RecoveredEpisode recover_episode(const std::string& partial, const std::string& out) {
  auto fail = [&](const std::string& why) {
    return std::runtime_error("recover " + partial + ": " + why);
  };
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  std::error_code ec;
  if (!fs::is_regular_file(partial, ec)) throw fail("no such file");
  if (out.empty()) throw fail("no output path given");
  if (fs::exists(out, ec))
    throw fail(out + " already exists; an episode is never overwritten: give another --out");
  // A file a writer left open (SWMR) opens for SWMR reading only; a finished one either way.
  const Id fapl(H5Pcreate(H5P_FILE_ACCESS));
  H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
  Id src(H5Fopen(partial.c_str(), H5F_ACC_RDONLY | H5F_ACC_SWMR_READ, fapl));
  if (!src.ok()) src.id = H5Fopen(partial.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (!src.ok())
    throw fail(
        "HDF5 cannot open it: not an episode, or one recorded without crash-safe writing "
        "(record.durable false), whose rows are only written at the end");
  const auto datasets = tick_datasets(src);
  if (std::find(datasets.begin(), datasets.end(), "action") == datasets.end() ||
      std::find(datasets.begin(), datasets.end(), "observations/qpos") == datasets.end())
    throw fail("has no /action or /observations/qpos: not an episode");
  hsize_t rows = rows_of(src, "action");
  for (const auto& d : datasets)
    rows = std::min(rows, rows_of(src, d));
  RecoveredEpisode report;
  report.was_finished = H5Lexists(src, kFlushedRowsDataset, H5P_DEFAULT) <= 0;
  if (!report.was_finished) {
    const Id m(H5Dopen2(src, kFlushedRowsDataset, H5P_DEFAULT));
    std::int64_t flushed = 0;
    if (!m.ok() || H5Dread(m, H5T_NATIVE_INT64, H5S_ALL, H5S_ALL, H5P_DEFAULT, &flushed) < 0)
      throw fail("its flush point cannot be read (damaged file)");
    rows = std::min<hsize_t>(rows, static_cast<hsize_t>(std::max<std::int64_t>(0, flushed)));
  }

  if (rows == 0)
    throw fail(
        "holds no tick yet (the recording ended before its first flush point): nothing "
        "to recover");
  const std::string tmp = out + ".recovering";
  fs::remove(tmp, ec);
  if (const auto parent = fs::path(out).parent_path(); !parent.empty())
    fs::create_directories(parent, ec);
  bool ok = true;
  {
    const Id dst(H5Fcreate(tmp.c_str(), H5F_ACC_EXCL, H5P_DEFAULT, fapl));
    if (!dst.ok()) throw fail("cannot create " + tmp + " (is the folder writable?)");
    hid_t dst_id = dst;
    ok = H5Ocopy(src, "observations", dst, "observations", H5P_DEFAULT, H5P_DEFAULT) >= 0 &&
         H5Ocopy(src, "action", dst, "action", H5P_DEFAULT, H5P_DEFAULT) >= 0 &&
         (H5Lexists(src, "policy_action", H5P_DEFAULT) <= 0 ||
          H5Ocopy(src, "policy_action", dst, "policy_action", H5P_DEFAULT, H5P_DEFAULT) >= 0) &&
         H5Aiterate2(src, H5_INDEX_NAME, H5_ITER_INC, nullptr, copy_attribute, &dst_id) >= 0;
    for (const auto& d : datasets)
      ok = ok && cut_and_hash(dst, d, rows);
    const std::int64_t ticks = static_cast<std::int64_t>(rows);
    const Id sp(H5Screate(H5S_SCALAR));
    if (H5Aexists(dst, "num_ticks") > 0) H5Adelete(dst, "num_ticks");
    const Id a(H5Acreate2(dst, "num_ticks", H5T_NATIVE_INT64, sp, H5P_DEFAULT, H5P_DEFAULT));
    ok = ok && a.ok() && H5Awrite(a, H5T_NATIVE_INT64, &ticks) >= 0;
    if (!report.was_finished)
      ok = ok && write_text(dst, "recording_cut",
                            "the recording ended without finishing (the process was killed or "
                            "crashed); recovered by avaloha recover: the " +
                                std::to_string(ticks) + " ticks up to its last flush point");
    ok = ok && H5Fflush(dst, H5F_SCOPE_GLOBAL) >= 0;
  }
  if (!ok) {
    fs::remove(tmp, ec);
    throw fail("copying the rows into " + out + " failed (disk full?)");
  }
  // link() refuses to replace a file, unlike rename(): an episode is never overwritten.
  if (::link(tmp.c_str(), out.c_str()) != 0) {
    const std::string why = std::strerror(errno);
    fs::remove(tmp, ec);
    throw fail("cannot name the episode " + out + ": " + why);
  }
  ::unlink(tmp.c_str());
  report.path = out;
  report.ticks = static_cast<std::int64_t>(rows);
  return report;
}

}  // namespace avaloha::host
