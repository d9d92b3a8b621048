// The episode reader (HDF5 C API).
#include "host/episode_reader.hpp"

#include <hdf5.h>
#include <openssl/evp.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

#include "digest_hex.hpp"

namespace avaloha::host {

struct EpisodeReader::File {
  hid_t file = -1;
  ~File() {
    if (file >= 0) H5Fclose(file);
  }
};

namespace {

// Closes an HDF5 id however the scope ends.
struct Id {
  hid_t id;
  herr_t (*close)(hid_t);
  ~Id() {
    if (id >= 0) close(id);
  }
};

// A dataset's shape and storage as the file claims them, checked before anything is read: a
// damaged header (a chunk dimension flipped from 320 to 8512) must be refused here, since HDF5
// itself may read past its buffers on it.
std::vector<hsize_t> checked_dims(hid_t d, int rank, const std::string& what,
                                  const std::string& shape = "") {
  const Id sp{H5Dget_space(d), H5Sclose};
  if (H5Sget_simple_extent_ndims(sp.id) != rank)
    throw std::runtime_error(what + " must be " + std::to_string(rank) + "-D" + shape);
  std::vector<hsize_t> dims(static_cast<std::size_t>(rank)), max(dims.size());
  H5Sget_simple_extent_dims(sp.id, dims.data(), max.data());
  double values = 1;
  for (int i = 0; i < rank; ++i) {
    if (max[i] != H5S_UNLIMITED && dims[i] > max[i])
      throw std::runtime_error(what + " is larger than its own maximum shape (damaged file)");
    values *= static_cast<double>(dims[i]);
  }
  if (values > static_cast<double>(1ULL << 33))
    throw std::runtime_error(what + " claims " + std::to_string(values) + " values (damaged file)");
  const Id plist{H5Dget_create_plist(d), H5Pclose};
  // Only the types episodes hold: uint8 frames, float32 rows, float64 tables. Anything else
  // (a flipped byte once made a frame's type 25,601 bytes wide) is never converted.
  const Id type{H5Dget_type(d), H5Tclose};
  const auto cls = H5Tget_class(type.id);
  const std::size_t elem = H5Tget_size(type.id);
  if (!((cls == H5T_INTEGER && elem == 1) || (cls == H5T_FLOAT && (elem == 4 || elem == 8))))
    throw std::runtime_error(what + " has values of " + std::to_string(elem) +
                             " bytes that are neither uint8 nor float32 / float64 (damaged file)");
  if (H5Pget_layout(plist.id) == H5D_CHUNKED) {
    std::vector<hsize_t> chunk(dims.size());
    if (H5Pget_chunk(plist.id, rank, chunk.data()) != rank)
      throw std::runtime_error(what + ": its chunks have another rank than the dataset (damaged)");
    double bytes = static_cast<double>(elem), needed = 1;
    for (int i = 0; i < rank; ++i) {
      if (chunk[i] == 0 || (max[i] != H5S_UNLIMITED && chunk[i] > max[i]))
        throw std::runtime_error(what + ": chunk dimension " + std::to_string(i) + " is " +
                                 std::to_string(chunk[i]) + " for a dataset of " +
                                 std::to_string(max[i]) + " (damaged file)");
      bytes *= static_cast<double>(chunk[i]);
      needed *= std::ceil(static_cast<double>(dims[i]) / static_cast<double>(chunk[i]));
    }
    if (bytes > static_cast<double>(1ULL << 30))
      throw std::runtime_error(what + ": chunks of " + std::to_string(bytes) +
                               " bytes (damaged file)");
    // Every row of an episode was written: an extent that needs more chunks than the file
    // holds claims rows that are not there (a flipped byte once claimed 17 billion of them,
    // which would then be read as fill for hours).
    hsize_t stored = 0;
    if (H5Dget_num_chunks(d, sp.id, &stored) < 0 || static_cast<double>(stored) < needed)
      throw std::runtime_error(what + " claims " + std::to_string(dims[0]) +
                               " rows, more than the file holds (" + std::to_string(stored) +
                               " of " + std::to_string(static_cast<std::uint64_t>(needed)) +
                               " chunks; damaged file)");
  } else if (static_cast<double>(H5Dget_storage_size(d)) < values * static_cast<double>(elem)) {
    throw std::runtime_error(what + " claims more values than the file holds (damaged file)");
  }
  return dims;
}

std::vector<double> read_matrix(hid_t file, const char* name, const std::string& path,
                                std::int64_t& rows, int& cols) {
  const Id d{H5Dopen2(file, name, H5P_DEFAULT), H5Dclose};
  if (d.id < 0)
    throw std::runtime_error(path + ": no dataset /" + name + " (not an ALOHA episode?)");
  const auto dims = checked_dims(d.id, 2, path + ": /" + name, " (ticks x joints)");
  std::vector<double> out(dims[0] * dims[1]);
  if (!out.empty() &&
      H5Dread(d.id, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    throw std::runtime_error(path + ": cannot read /" + std::string(name) + " (corrupt?)");
  rows = static_cast<std::int64_t>(dims[0]);
  cols = static_cast<int>(dims[1]);
  return out;
}

}  // namespace

EpisodeReader::EpisodeReader(const std::string& path)
    : path_(path), file_(std::make_unique<File>()) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  if (H5Fis_hdf5(path.c_str()) <= 0)
    throw std::runtime_error(path + ": not an HDF5 file (missing, truncated or corrupt)");
  file_->file = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file_->file < 0) throw std::runtime_error(path + ": cannot open");
  std::int64_t rows_q = 0, rows_a = 0;
  int cols_a = 0;
  qpos_ = read_matrix(file_->file, "observations/qpos", path, rows_q, joints_);
  action_ = read_matrix(file_->file, "action", path, rows_a, cols_a);
  if (rows_q != rows_a || cols_a != joints_)
    throw std::runtime_error(path + ": /observations/qpos and /action differ in shape");
  ticks_ = rows_q;
  const hid_t g = H5Gopen2(file_->file, "observations/images", H5P_DEFAULT);
  if (g >= 0) {
    H5G_info_t info{};
    H5Gget_info(g, &info);
    for (hsize_t i = 0; i < info.nlinks; ++i) {
      char name[256];
      if (H5Lget_name_by_idx(g, ".", H5_INDEX_CRT_ORDER, H5_ITER_INC, i, name, sizeof name,
                             H5P_DEFAULT) < 0 &&
          H5Lget_name_by_idx(g, ".", H5_INDEX_NAME, H5_ITER_INC, i, name, sizeof name,
                             H5P_DEFAULT) < 0)
        continue;
      cameras_.emplace_back(name);
    }
    H5Gclose(g);
  }
  for (const auto& c : cameras_) {
    const std::string what = path + ": /observations/images/" + c;
    const Id d{H5Dopen2(file_->file, ("observations/images/" + c).c_str(), H5P_DEFAULT), H5Dclose};
    if (d.id < 0)
      throw std::runtime_error(what +
                               " cannot be opened as a dataset (damaged file: its header fails "
                               "HDF5's checksum, or it is no dataset)");
    const auto dims = checked_dims(d.id, 4, what + " (ticks x height x width x 3)");
    if (dims[3] != 3) throw std::runtime_error(what + " must hold RGB frames (last dimension 3)");
    if (static_cast<std::int64_t>(dims[0]) != ticks_)
      throw std::runtime_error(what + " has " + std::to_string(dims[0]) + " frames for " +
                               std::to_string(ticks_) + " ticks");
  }
}

EpisodeReader::~EpisodeReader() = default;

std::vector<double> EpisodeReader::matrix(const std::string& dataset, std::int64_t& rows,
                                          int& cols) const {
  return read_matrix(file_->file, dataset.c_str(), path_, rows, cols);
}

bool EpisodeReader::has_dataset(const std::string& dataset) const noexcept {
  // Each link on the way must exist before the next is asked for (H5Lexists' rule).
  std::string path;
  std::size_t from = 0;
  while (from <= dataset.size()) {
    const std::size_t slash = dataset.find('/', from);
    path = dataset.substr(0, slash);
    if (H5Lexists(file_->file, path.c_str(), H5P_DEFAULT) <= 0) return false;
    if (slash == std::string::npos) break;
    from = slash + 1;
  }
  H5O_info_t info{};
  return H5Oget_info_by_name(file_->file, dataset.c_str(), &info, H5P_DEFAULT) >= 0 &&
         info.type == H5O_TYPE_DATASET;
}

void EpisodeReader::frame(const std::string& camera, std::int64_t tick,
                          std::vector<std::uint8_t>& rgb, int& width, int& height) const {
  const std::string name = "observations/images/" + camera;
  const hid_t d = H5Dopen2(file_->file, name.c_str(), H5P_DEFAULT);
  if (d < 0) throw std::runtime_error(path_ + ": no camera '" + camera + "'");
  const hid_t fs = H5Dget_space(d);
  hsize_t dims[4] = {0, 0, 0, 0};
  if (H5Sget_simple_extent_ndims(fs) != 4) {
    H5Sclose(fs);
    H5Dclose(d);
    throw std::runtime_error(path_ + ": /" + name + " must be ticks x height x width x 3");
  }
  H5Sget_simple_extent_dims(fs, dims, nullptr);
  if (tick < 0 || static_cast<hsize_t>(tick) >= dims[0] || dims[3] != 3) {
    H5Sclose(fs);
    H5Dclose(d);
    throw std::runtime_error(path_ + ": /" + name + " has no frame " + std::to_string(tick));
  }
  height = static_cast<int>(dims[1]);
  width = static_cast<int>(dims[2]);
  rgb.resize(dims[1] * dims[2] * 3);
  const hsize_t start[4] = {static_cast<hsize_t>(tick), 0, 0, 0};
  const hsize_t count[4] = {1, dims[1], dims[2], 3};
  H5Sselect_hyperslab(fs, H5S_SELECT_SET, start, nullptr, count, nullptr);
  const hid_t ms = H5Screate_simple(4, count, nullptr);
  const bool ok = H5Dread(d, H5T_NATIVE_UINT8, ms, fs, H5P_DEFAULT, rgb.data()) >= 0;
  H5Sclose(ms);
  H5Sclose(fs);
  H5Dclose(d);
  if (!ok)
    throw std::runtime_error(path_ + ": cannot read frame " + std::to_string(tick) + " of " +
                             camera);
}

namespace {
std::string string_attribute(hid_t obj, const std::string& name) {
  if (H5Aexists(obj, name.c_str()) <= 0) return "";
  const hid_t a = H5Aopen(obj, name.c_str(), H5P_DEFAULT);
  const hid_t t = H5Aget_type(a);
  std::string out;
  if (H5Tget_class(t) == H5T_STRING && H5Tis_variable_str(t) > 0) {
    // Files from before fixed-size strings (episode_recorder.cpp): their global heap is
    // unchecked by HDF5, so a damaged one can still hurt this read.
    const hid_t mt = H5Tcopy(H5T_C_S1);
    H5Tset_size(mt, H5T_VARIABLE);
    H5Tset_cset(mt, H5Tget_cset(t));
    char* p = nullptr;
    if (H5Aread(a, mt, &p) >= 0 && p) {
      out = p;
      H5free_memory(p);
    }
    H5Tclose(mt);
  } else if (H5Tget_class(t) == H5T_STRING) {
    const hid_t sp = H5Aget_space(a);
    const std::size_t size = H5Tget_size(t);
    // A scalar of at most 1 MB: a damaged header cannot make this allocate without bound.
    if (H5Sget_simple_extent_type(sp) == H5S_SCALAR && size > 0 && size <= (1u << 20)) {
      std::string buf(size, '\0');
      const hid_t mt = H5Tcopy(t);
      if (H5Aread(a, mt, buf.data()) >= 0) out = buf.substr(0, buf.find('\0'));
      H5Tclose(mt);
    }
    H5Sclose(sp);
  }
  H5Tclose(t);
  H5Aclose(a);
  return out;
}

// SHA-256 of a dataset's values as stored (float32 or uint8), read a block of rows at a time.
std::string dataset_sha256(hid_t d, const std::string& what) {
  const Id sp{H5Dget_space(d), H5Sclose};
  const int rank = H5Sget_simple_extent_ndims(sp.id);
  if (rank < 1 || rank > 4) throw std::runtime_error(what + ": unexpected rank");
  hsize_t dims[4] = {0, 1, 1, 1};
  const auto checked = checked_dims(d, rank, what);  // sizes and type against the file first
  std::copy(checked.begin(), checked.end(), dims);
  const Id type{H5Dget_type(d), H5Tclose};
  const bool bytes = H5Tget_class(type.id) == H5T_INTEGER && H5Tget_size(type.id) == 1;
  // Joint rows are float32; whole tables (the teleop input) float64: each hashed as stored.
  const bool wide = H5Tget_class(type.id) == H5T_FLOAT && H5Tget_size(type.id) == 8;
  const hid_t mem = bytes ? H5T_NATIVE_UINT8 : wide ? H5T_NATIVE_DOUBLE : H5T_NATIVE_FLOAT;
  const std::size_t elem = bytes ? 1 : wide ? sizeof(double) : sizeof(float);
  hsize_t per_row = 1;
  for (int i = 1; i < rank; ++i)
    per_row *= dims[i];
  const hsize_t block = std::max<hsize_t>(1, (4u << 20) / std::max<hsize_t>(1, per_row * elem));
  std::vector<unsigned char> buf;
  EVP_MD_CTX* ctx = EVP_MD_CTX_new();
  EVP_DigestInit_ex(ctx, EVP_sha256(), nullptr);
  bool ok = true;
  for (hsize_t r = 0; ok && r < dims[0]; r += block) {
    hsize_t start[4] = {r, 0, 0, 0}, count[4] = {std::min(block, dims[0] - r), 0, 0, 0};
    for (int i = 1; i < rank; ++i)
      count[i] = dims[i];
    buf.resize(count[0] * per_row * elem);
    const Id fs{H5Dget_space(d), H5Sclose};
    H5Sselect_hyperslab(fs.id, H5S_SELECT_SET, start, nullptr, count, nullptr);
    const Id ms{H5Screate_simple(rank, count, nullptr), H5Sclose};
    ok = H5Dread(d, mem, ms.id, fs.id, H5P_DEFAULT, buf.data()) >= 0;
    if (ok) EVP_DigestUpdate(ctx, buf.data(), buf.size());
  }
  const std::string out = detail::finish_hex(ctx);
  EVP_MD_CTX_free(ctx);
  if (!ok) throw std::runtime_error(what + " cannot be read (damaged file)");
  return out;
}

herr_t collect_dataset(hid_t, const char* name, const H5O_info_t* info, void* out) {
  if (info->type == H5O_TYPE_DATASET)
    static_cast<std::vector<std::string>*>(out)->emplace_back(name);
  return 0;
}
}  // namespace

std::string EpisodeReader::text_attribute(const std::string& name) const {
  return string_attribute(file_->file, name);
}

EpisodeReader::Checksums EpisodeReader::verify_checksums() const {
  std::vector<std::string> names;
  H5Ovisit2(file_->file, H5_INDEX_NAME, H5_ITER_INC, collect_dataset, &names, H5O_INFO_BASIC);
  Checksums r;
  for (const auto& name : names) {
    const Id d{H5Dopen2(file_->file, name.c_str(), H5P_DEFAULT), H5Dclose};
    const std::string stored = string_attribute(d.id, "sha256");
    if (stored.empty()) {
      r.without.push_back(name);
      continue;
    }
    const std::string what = path_ + ": /" + name;
    if (dataset_sha256(d.id, what) != stored)
      throw std::runtime_error(what +
                               " does not match its checksum: changed or damaged since it "
                               "was recorded");
    r.checked.push_back(name);
  }
  return r;
}

std::vector<std::string> EpisodeReader::text_list_attribute(const std::string& name) const {
  std::vector<std::string> out;
  const hid_t obj = file_->file;
  if (H5Aexists(obj, name.c_str()) <= 0) return out;
  const Id a{H5Aopen(obj, name.c_str(), H5P_DEFAULT), H5Aclose};
  const Id t{H5Aget_type(a.id), H5Tclose};
  const Id sp{H5Aget_space(a.id), H5Sclose};
  if (H5Tget_class(t.id) != H5T_STRING || H5Sget_simple_extent_ndims(sp.id) != 1) return out;
  hsize_t n = 0;
  H5Sget_simple_extent_dims(sp.id, &n, nullptr);
  // Bounded, as the other attributes: a damaged header cannot make this allocate without end.
  if (n == 0 || n > 100000) return out;
  if (H5Tis_variable_str(t.id) > 0) {
    const Id mt{H5Tcopy(H5T_C_S1), H5Tclose};
    H5Tset_size(mt.id, H5T_VARIABLE);
    std::vector<char*> p(n, nullptr);
    if (H5Aread(a.id, mt.id, p.data()) >= 0)
      for (char* s : p)
        out.emplace_back(s ? s : "");
    H5Dvlen_reclaim(mt.id, sp.id, H5P_DEFAULT, p.data());
    return out;
  }
  const std::size_t size = H5Tget_size(t.id);
  if (size == 0 || size > 4096) return out;
  std::string buf(n * size, '\0');
  const Id mt{H5Tcopy(t.id), H5Tclose};
  if (H5Aread(a.id, mt.id, buf.data()) < 0) return out;
  for (hsize_t i = 0; i < n; ++i) {
    const std::string one = buf.substr(i * size, size);
    out.push_back(one.substr(0, one.find('\0')));
  }
  return out;
}

double EpisodeReader::number_attribute(const std::string& name, double fallback) const {
  if (H5Aexists(file_->file, name.c_str()) <= 0) return fallback;
  const hid_t a = H5Aopen(file_->file, name.c_str(), H5P_DEFAULT);
  double v = fallback;
  if (H5Aread(a, H5T_NATIVE_DOUBLE, &v) < 0) v = fallback;
  H5Aclose(a);
  return v;
}

}  // namespace avaloha::host
