// libFuzzer target: the episode reader on small generated HDF5 files. The input picks what a
// file from elsewhere (another recorder, h5py, a damaged copy of ours) could hold: the joint
// datasets' ranks, shapes, chunk shapes and types, cameras of any shape, a frame count that
// disagrees, attributes and stored checksums. The reader opens it and reads everything, or
// refuses it with a std::runtime_error naming the file; it never crashes or reads past a buffer.
#include <hdf5.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <stdexcept>
#include <string>
#include <vector>

#include "host/episode_reader.hpp"

namespace {

struct Bytes {
  const std::uint8_t* data;
  std::size_t size, at = 0;
  unsigned next(unsigned mod) { return mod == 0 ? 0 : (at < size ? data[at++] : 0u) % mod; }
};

void dataset(hid_t parent, const char* name, Bytes& in, int want_rank, hsize_t rows) {
  const int rank =
      static_cast<int>(in.next(4)) == 0 ? want_rank - 1 + static_cast<int>(in.next(3)) : want_rank;
  if (rank < 1 || rank > 4) return;
  hsize_t dims[4], max[4], chunk[4];
  for (int i = 0; i < rank; ++i) {
    dims[i] = i == 0 ? rows : 1 + in.next(6);
    if (i == rank - 1 && want_rank == 4 && in.next(4)) dims[i] = 3;
    max[i] = i == 0 && in.next(2) ? H5S_UNLIMITED : dims[i];
    chunk[i] = 1 + in.next(static_cast<unsigned>(std::max<hsize_t>(1, dims[i])));
  }
  const hid_t sp = H5Screate_simple(rank, dims, max);
  const hid_t plist = H5Pcreate(H5P_DATASET_CREATE);
  if (in.next(4) || max[0] == H5S_UNLIMITED) H5Pset_chunk(plist, rank, chunk);
  if (in.next(3) == 0 && H5Pget_layout(plist) == H5D_CHUNKED) H5Pset_deflate(plist, 1);
  const hid_t types[] = {H5T_IEEE_F32LE, H5T_IEEE_F64LE, H5T_STD_U8LE, H5T_STD_I32LE};
  const hid_t t = want_rank == 4 && in.next(4) ? H5T_STD_U8LE : types[in.next(4)];
  const hid_t d = H5Dcreate2(parent, name, t, sp, H5P_DEFAULT, plist, H5P_DEFAULT);
  if (d >= 0) {
    hsize_t n = 1;
    for (int i = 0; i < rank; ++i)
      n *= dims[i];
    std::vector<double> values(n);
    for (auto& v : values)
      v = static_cast<double>(in.next(256)) / 16.0;
    if (n > 0) H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, values.data());
    if (in.next(3) == 0) {  // a stored checksum, right or wrong
      const hid_t st = H5Tcopy(H5T_C_S1);
      H5Tset_size(st, H5T_VARIABLE);
      const hid_t as = H5Screate(H5S_SCALAR);
      const hid_t a = H5Acreate2(d, "sha256", st, as, H5P_DEFAULT, H5P_DEFAULT);
      const std::string v(64, static_cast<char>('0' + in.next(10)));
      const char* pv = v.c_str();
      if (a >= 0) {
        H5Awrite(a, st, &pv);
        H5Aclose(a);
      }
      H5Sclose(as);
      H5Tclose(st);
    }
    H5Dclose(d);
  }
  H5Pclose(plist);
  H5Sclose(sp);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  static const std::string path =
      "/tmp/fuzz_episode_" + std::to_string(::getpid()) + ".hdf5";  // one per fuzzing process
  Bytes in{data, size};
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (f < 0) return 0;
  const hsize_t rows = in.next(5);
  const hid_t obs = H5Gcreate2(f, "observations", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (in.next(8)) dataset(obs, "qpos", in, 2, rows);
  if (in.next(8)) dataset(f, "action", in, 2, in.next(4) ? rows : in.next(5));
  if (in.next(2)) dataset(obs, "qvel", in, 2, rows);
  if (in.next(4)) {
    const hid_t img = H5Gcreate2(obs, "images", H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
    const unsigned cams = in.next(3);
    for (unsigned c = 0; c < cams; ++c)
      dataset(img, c == 0 ? "cam_a" : "cam_b", in, 4, in.next(4) ? rows : in.next(5));
    H5Gclose(img);
  }
  H5Gclose(obs);
  H5Fclose(f);
  try {
    const avaloha::host::EpisodeReader ep(path);
    std::vector<std::uint8_t> rgb;
    int w = 0, h = 0;
    for (const auto& cam : ep.cameras())
      for (std::int64_t t = 0; t < ep.ticks(); ++t)
        ep.frame(cam, t, rgb, w, h);
    if (ep.qpos().size() != static_cast<std::size_t>(ep.ticks() * ep.joints())) std::abort();
    (void)ep.verify_checksums();
    (void)ep.text_attribute("task");
  } catch (const std::runtime_error& e) {
    if (std::string(e.what()).rfind(path, 0) != 0) std::abort();  // names the file
  }
  return 0;
}
