// The episode reader (HDF5 C API).
#include "host/episode_reader.hpp"

#include <hdf5.h>

#include <stdexcept>

namespace avaloha::host {

struct EpisodeReader::File {
  hid_t file = -1;
  ~File() {
    if (file >= 0) H5Fclose(file);
  }
};

namespace {

std::vector<double> read_matrix(hid_t file, const char* name, const std::string& path,
                                std::int64_t& rows, int& cols) {
  const hid_t d = H5Dopen2(file, name, H5P_DEFAULT);
  if (d < 0) throw std::runtime_error(path + ": no dataset /" + name + " (not an ALOHA episode?)");
  const hid_t sp = H5Dget_space(d);
  hsize_t dims[2] = {0, 0};
  const int rank = H5Sget_simple_extent_ndims(sp);
  if (rank != 2) {
    H5Sclose(sp);
    H5Dclose(d);
    throw std::runtime_error(path + ": /" + std::string(name) + " must be 2-D (ticks x joints)");
  }
  H5Sget_simple_extent_dims(sp, dims, nullptr);
  std::vector<double> out(dims[0] * dims[1]);
  const bool ok =
      out.empty() || H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0;
  H5Sclose(sp);
  H5Dclose(d);
  if (!ok) throw std::runtime_error(path + ": cannot read /" + std::string(name) + " (corrupt?)");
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
}

EpisodeReader::~EpisodeReader() = default;

std::vector<double> EpisodeReader::matrix(const std::string& dataset, std::int64_t& rows,
                                          int& cols) const {
  return read_matrix(file_->file, dataset.c_str(), path_, rows, cols);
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

std::string EpisodeReader::text_attribute(const std::string& name) const {
  if (H5Aexists(file_->file, name.c_str()) <= 0) return "";
  const hid_t a = H5Aopen(file_->file, name.c_str(), H5P_DEFAULT);
  const hid_t t = H5Aget_type(a);
  std::string out;
  if (H5Tget_class(t) == H5T_STRING) {
    const hid_t mt = H5Tcopy(H5T_C_S1);
    H5Tset_size(mt, H5T_VARIABLE);
    H5Tset_cset(mt, H5Tget_cset(t));
    char* p = nullptr;
    if (H5Tis_variable_str(t) > 0 && H5Aread(a, mt, &p) >= 0 && p) {
      out = p;
      H5free_memory(p);
    }
    H5Tclose(mt);
  }
  H5Tclose(t);
  H5Aclose(a);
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
