// safetensors: an 8-byte little-endian header length, a JSON header, then the tensor bytes.
#include "host/act/safetensors.hpp"
#include "hal/json_file.hpp"

#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <numeric>
#include <stdexcept>

namespace avaloha::act {
namespace {

using json = nlohmann::json;
constexpr std::uint64_t kMaxHeader = 100'000'000;

std::size_t dtype_size(const std::string& d) {
  static const std::map<std::string, std::size_t> sizes = {
      {"BOOL", 1},    {"U8", 1},          {"I8", 1},          {"F8_E4M3", 1}, {"F8_E5M2", 1},
      {"F8_E8M0", 1}, {"F8_E4M3FNUZ", 1}, {"F8_E5M2FNUZ", 1}, {"I16", 2},     {"U16", 2},
      {"F16", 2},     {"BF16", 2},        {"I32", 4},         {"U32", 4},     {"F32", 4},
      {"F64", 8},     {"I64", 8},         {"U64", 8},         {"C64", 8}};
  const auto it = sizes.find(d);
  return it == sizes.end() ? 0 : it->second;
}

float half_to_float(std::uint16_t h) {
  const std::uint32_t sign = (h & 0x8000u) << 16;
  std::uint32_t exp = (h >> 10) & 0x1F, mant = h & 0x3FF;
  std::uint32_t bits;
  if (exp == 0) {
    if (mant == 0) {
      bits = sign;
    } else {  // subnormal: normalise
      exp = 127 - 15 + 1;
      while (!(mant & 0x400)) {
        mant <<= 1;
        --exp;
      }
      bits = sign | (exp << 23) | ((mant & 0x3FF) << 13);
    }
  } else if (exp == 31) {
    bits = sign | 0x7F800000u | (mant << 13);
  } else {
    bits = sign | ((exp - 15 + 127) << 23) | (mant << 13);
  }
  float f;
  std::memcpy(&f, &bits, 4);
  return f;
}

}  // namespace

std::int64_t TensorInfo::numel() const noexcept {
  return std::accumulate(shape.begin(), shape.end(), std::int64_t{1}, std::multiplies<>());
}

SafetensorsFile SafetensorsFile::read(const std::string& path) {
  hal::require_regular_file(path, "weights file", 64ull << 30);  // a folder, a FIFO: named
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error(path + ": cannot be read");
  std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(in)),
                                  std::istreambuf_iterator<char>());
  return parse(std::move(bytes), path);
}

SafetensorsFile SafetensorsFile::parse(std::vector<std::uint8_t> bytes, const std::string& name) {
  auto bad = [&](const std::string& why) {
    return std::runtime_error(name + ": not a valid safetensors file: " + why);
  };
  if (bytes.size() < 8) throw bad("shorter than its 8-byte header length");
  std::uint64_t n = 0;
  for (int i = 7; i >= 0; --i)
    n = (n << 8) | bytes[i];
  if (n > kMaxHeader) throw bad("header length " + std::to_string(n) + " exceeds 100 MB");
  if (n > bytes.size() - 8)
    throw bad("header length " + std::to_string(n) + " runs past the end of the file (" +
              std::to_string(bytes.size()) + " bytes)");
  if (n == 0 || bytes[8] != '{') throw bad("the header does not start with '{'");
  json header;
  try {
    header = json::parse(bytes.begin() + 8, bytes.begin() + 8 + static_cast<long>(n));
  } catch (const json::exception& e) {
    throw bad(std::string("the header is not JSON (") + e.what() + ")");
  }
  if (!header.is_object()) throw bad("the header is not a JSON object");
  SafetensorsFile f;
  f.name_ = name;
  f.data_start_ = 8 + n;
  const std::size_t buffer = bytes.size() - f.data_start_;
  for (const auto& [key, v] : header.items()) {
    if (key == "__metadata__") {
      if (!v.is_object()) throw bad("__metadata__ must map strings to strings");
      for (const auto& [mk, mv] : v.items()) {
        if (!mv.is_string()) throw bad("__metadata__ value of '" + mk + "' is not a string");
        f.metadata_[mk] = mv.get<std::string>();
      }
      continue;
    }
    if (!v.is_object() || !v.contains("dtype") || !v.contains("shape") ||
        !v.contains("data_offsets"))
      throw bad("tensor '" + key + "' needs dtype, shape and data_offsets");
    TensorInfo t;
    t.name = key;
    try {
      t.dtype = v["dtype"].get<std::string>();
      t.shape = v["shape"].get<std::vector<std::int64_t>>();
      const auto off = v["data_offsets"].get<std::vector<std::uint64_t>>();
      if (off.size() != 2) throw bad("tensor '" + key + "': data_offsets must be [begin, end]");
      t.begin = off[0];
      t.end = off[1];
    } catch (const json::exception&) {
      throw bad("tensor '" + key + "': dtype must be a string, shape and data_offsets integers");
    }
    const auto size = dtype_size(t.dtype);
    if (size == 0) throw bad("tensor '" + key + "': unknown dtype '" + t.dtype + "'");
    if (std::any_of(t.shape.begin(), t.shape.end(), [](std::int64_t d) { return d < 0; }))
      throw bad("tensor '" + key + "': negative dimension");
    // The element count of a shape no buffer can hold wraps: refuse it before numel() is used.
    std::uint64_t count = 1;
    for (const auto d : t.shape) {
      const auto ud = static_cast<std::uint64_t>(d);
      if (ud != 0 && count > buffer / ud)
        throw bad("tensor '" + key + "': shape " + v["shape"].dump() +
                  " holds more values than the " + std::to_string(buffer) + "-byte buffer");
      count *= ud;
    }
    if (t.end < t.begin || t.end > buffer)
      throw bad("tensor '" + key + "': data_offsets [" + std::to_string(t.begin) + ", " +
                std::to_string(t.end) + ") outside the " + std::to_string(buffer) + "-byte buffer");
    if (t.end - t.begin != static_cast<std::size_t>(t.numel()) * size)
      throw bad("tensor '" + key + "': " + std::to_string(t.end - t.begin) +
                " bytes for shape of " + std::to_string(t.numel()) + " " + t.dtype + " values");
    f.tensors_.push_back(std::move(t));
  }
  // The tensors tile the buffer exactly: no overlap, no hole.
  std::vector<const TensorInfo*> by_offset;
  for (const auto& t : f.tensors_)
    by_offset.push_back(&t);
  std::sort(by_offset.begin(), by_offset.end(),
            [](const TensorInfo* a, const TensorInfo* b) { return a->begin < b->begin; });
  std::size_t at = 0;
  for (const auto* t : by_offset) {
    if (t->begin != at)
      throw bad("tensor '" + t->name + "' starts at " + std::to_string(t->begin) + ", expected " +
                std::to_string(at) + " (overlap or hole)");
    at = t->end;
  }
  if (at != buffer)
    throw bad(std::to_string(buffer - at) + " bytes after the last tensor belong to none");
  std::sort(f.tensors_.begin(), f.tensors_.end(),
            [](const TensorInfo& a, const TensorInfo& b) { return a.name < b.name; });
  f.file_ = std::move(bytes);
  return f;
}

const TensorInfo* SafetensorsFile::find(std::string_view name) const noexcept {
  const auto it =
      std::lower_bound(tensors_.begin(), tensors_.end(), name,
                       [](const TensorInfo& t, std::string_view n) { return t.name < n; });
  return it != tensors_.end() && it->name == name ? &*it : nullptr;
}

std::span<const std::uint8_t> SafetensorsFile::bytes(const TensorInfo& t) const noexcept {
  return std::span<const std::uint8_t>(file_).subspan(data_start_ + t.begin, t.end - t.begin);
}

std::vector<float> SafetensorsFile::floats(const TensorInfo& t) const {
  const auto b = bytes(t);
  std::vector<float> out(static_cast<std::size_t>(t.numel()));
  if (t.dtype == "F32") {
    std::memcpy(out.data(), b.data(), b.size());  // little-endian host (x86-64, aarch64)
  } else if (t.dtype == "F64") {
    for (std::size_t i = 0; i < out.size(); ++i) {
      double d;
      std::memcpy(&d, b.data() + 8 * i, 8);
      out[i] = static_cast<float>(d);
    }
  } else if (t.dtype == "F16" || t.dtype == "BF16") {
    for (std::size_t i = 0; i < out.size(); ++i) {
      const std::uint16_t h = static_cast<std::uint16_t>(b[2 * i] | (b[2 * i + 1] << 8));
      if (t.dtype == "F16") {
        out[i] = half_to_float(h);
      } else {
        const std::uint32_t bits = static_cast<std::uint32_t>(h) << 16;
        std::memcpy(&out[i], &bits, 4);
      }
    }
  } else if (t.dtype == "I64" || t.dtype == "I32" || t.dtype == "I16" || t.dtype == "I8" ||
             t.dtype == "U64" || t.dtype == "U32" || t.dtype == "U16" || t.dtype == "U8" ||
             t.dtype == "BOOL") {
    // Integer statistics (LeRobot's `count`) as float32, as LeRobot's own loader casts them.
    const std::size_t size = dtype_size(t.dtype);
    const bool is_signed = t.dtype[0] == 'I';
    for (std::size_t i = 0; i < out.size(); ++i) {
      std::uint64_t u = 0;
      std::memcpy(&u, b.data() + size * i, size);  // little-endian host
      if (is_signed && size < 8 && (u >> (8 * size - 1)) & 1u) u |= ~std::uint64_t{0} << (8 * size);
      out[i] = is_signed ? static_cast<float>(static_cast<std::int64_t>(u)) : static_cast<float>(u);
    }
  } else {
    throw std::runtime_error(name_ + ": tensor '" + t.name + "' is " + t.dtype +
                             ", not a number type avaloha reads");
  }
  return out;
}

void write_safetensors(const std::string& path, const std::vector<TensorToWrite>& tensors,
                       const std::map<std::string, std::string>& metadata) {
  std::vector<const TensorToWrite*> order;
  for (const auto& t : tensors)
    order.push_back(&t);
  std::sort(order.begin(), order.end(),
            [](const TensorToWrite* a, const TensorToWrite* b) { return a->name < b->name; });
  json header = json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::size_t at = 0;
  for (std::size_t i = 0; i < order.size(); ++i) {
    const auto& t = *order[i];
    if (i > 0 && order[i - 1]->name == t.name)
      throw std::runtime_error(path + ": tensor '" + t.name + "' given twice");
    const auto n =
        std::accumulate(t.shape.begin(), t.shape.end(), std::int64_t{1}, std::multiplies<>());
    if (n != static_cast<std::int64_t>(t.values.size()))
      throw std::runtime_error(path + ": tensor '" + t.name + "' has " +
                               std::to_string(t.values.size()) + " values for its shape");
    header[t.name] = {{"dtype", "F32"}, {"shape", t.shape}, {"data_offsets", {at, at + 4 * n}}};
    at += 4 * static_cast<std::size_t>(n);
  }
  std::string h = header.dump();
  h.append((8 - h.size() % 8) % 8, ' ');
  const auto tmp = path + ".tmp";
  {
    std::ofstream out(tmp, std::ios::binary);
    if (!out) throw std::runtime_error(path + ": cannot be written");
    std::uint8_t len[8];
    for (int i = 0; i < 8; ++i)
      len[i] = static_cast<std::uint8_t>(static_cast<std::uint64_t>(h.size()) >> (8 * i));
    out.write(reinterpret_cast<const char*>(len), 8);
    out.write(h.data(), static_cast<std::streamsize>(h.size()));
    for (const auto* t : order)
      out.write(reinterpret_cast<const char*>(t->values.data()),
                static_cast<std::streamsize>(t->values.size() * 4));
    out.close();  // the last buffer reaches the disk here, and can fail here
    if (!out) {
      std::error_code ec;
      std::filesystem::remove(tmp, ec);
      throw std::runtime_error(path + ": write failed (disk full?)");
    }
  }
  std::filesystem::rename(tmp, path);
}

}  // namespace avaloha::act
