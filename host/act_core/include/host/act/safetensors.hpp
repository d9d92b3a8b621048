// The safetensors file format (LeRobot's checkpoints): read with every rule of the format checked,
// write as the Rust/Python writers do. Torch-free: tensors come out as bytes or float32.
#pragma once

#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <string_view>
#include <vector>

namespace avaloha::act {

struct TensorInfo {
  std::string name;
  std::string dtype;  // "F32", "F64", "F16", "BF16", "I64", ...
  std::vector<std::int64_t> shape;
  std::size_t begin = 0, end = 0;  // byte offsets into the data buffer, end exclusive

  std::int64_t numel() const noexcept;
};

class SafetensorsFile {
 public:
  // Throws std::runtime_error naming the file and the first broken rule.
  static SafetensorsFile read(const std::string& path);
  static SafetensorsFile parse(std::vector<std::uint8_t> bytes, const std::string& name);

  const std::vector<TensorInfo>& tensors() const noexcept { return tensors_; }
  const TensorInfo* find(std::string_view name) const noexcept;
  const std::map<std::string, std::string>& metadata() const noexcept { return metadata_; }
  // The values of a floating-point or integer tensor as float32; throws for other dtypes (F8, C64).
  std::vector<float> floats(const TensorInfo& t) const;
  std::span<const std::uint8_t> bytes(const TensorInfo& t) const noexcept;

 private:
  std::string name_;
  std::vector<std::uint8_t> file_;
  std::size_t data_start_ = 0;
  std::vector<TensorInfo> tensors_;
  std::map<std::string, std::string> metadata_;
};

struct TensorToWrite {
  std::string name;
  std::vector<std::int64_t> shape;
  std::vector<float> values;  // row-major, prod(shape) of them
};

// Writes F32 tensors sorted by name, the header padded with spaces to a multiple of 8 bytes;
// throws std::runtime_error on a shape/size mismatch, a duplicate name or an I/O failure.
void write_safetensors(const std::string& path, const std::vector<TensorToWrite>& tensors,
                       const std::map<std::string, std::string>& metadata = {{"format", "pt"}});

}  // namespace avaloha::act
