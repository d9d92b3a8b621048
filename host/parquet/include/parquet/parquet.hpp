// A small Parquet reader and writer for the subset LeRobot's datasets use (docs/DEPENDENCIES.md
// says why it exists: Debian 12 has no Arrow): flat columns of booleans, 32/64-bit integers,
// floats, doubles and UTF-8 strings, and list columns of them (lists of lists written nested,
// read flattened); PLAIN and dictionary encodings;
// uncompressed, Snappy or Zstandard pages; data pages v1 and v2; several row groups. The file's
// metadata is Thrift's compact protocol (libthrift), as the format defines it. No robot, no torch.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace avaloha::parquet {

// A file that cannot be read or written: names the file and what (the column, the encoding, the
// codec, the page) is wrong or not supported.
struct ParquetError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

enum class Physical : std::uint8_t { kBoolean, kInt32, kInt64, kFloat, kDouble, kByteArray };
enum class Codec : std::uint8_t { kUncompressed, kSnappy, kZstd };

struct Column {
  std::string name;
  Physical type = Physical::kDouble;
  bool utf8 = false;  // kByteArray: a string column
  bool list = false;  // every row a list of values (a shape [N] feature)
  // A list column: lists of lists when > 1 (LeRobot's image statistics, 3x1x1), every level the
  // standard three-level LIST. Read back flattened: depth 1, each row's values in order.
  int depth = 1;
};

// One column's values, in rows: scalars one a row; a list column's values flattened with
// `offsets` (size rows + 1). Booleans and integers in `ints`, floats and doubles in `reals`
// (a float column's values are exactly representable), byte arrays in `texts`.
struct ColumnValues {
  std::vector<std::int64_t> ints;
  std::vector<double> reals;
  std::vector<std::string> texts;
  std::vector<std::int64_t> offsets;
  // depth > 1: each inner level's offsets, outer first; `offsets` index the first inner level's
  // lists, the last inner level indexes the values.
  std::vector<std::vector<std::int64_t>> inner;
  std::size_t size() const noexcept { return ints.size() + reals.size() + texts.size(); }
};

struct Table {
  std::vector<Column> columns;
  std::vector<ColumnValues> values;  // one per column
  std::int64_t rows = 0;
  std::vector<std::pair<std::string, std::string>> metadata;  // the file's key-value metadata
  std::vector<std::int64_t> row_groups;  // read_file: the rows of each row group (not written)
  // The column of a name; throws ParquetError naming it when there is none.
  std::size_t index(const std::string& name) const;
};

struct WriteOptions {
  Codec codec = Codec::kZstd;
  std::int64_t row_group_rows = 100'000;  // rows per row group (and per data page)
  // The rows of each row group in order (they add up to the table's rows), e.g. one an episode
  // as LeRobot writes its data; empty: row_group_rows each.
  std::vector<std::int64_t> row_groups;
  bool dictionary = false;  // dictionary-encode string columns (as pyarrow does by default)
  bool page_v2 = false;     // data pages v2 (levels outside the compressed values), else v1
};

// Writes `table` to `path` (written beside it, then renamed into place: never a half file under
// the name). Throws ParquetError (a ragged column, values of the wrong kind, the disk).
void write_file(const std::string& path, const Table& table, const WriteOptions& options = {});
// The bytes of the file write_file would write.
std::string write_bytes(const Table& table, const WriteOptions& options = {});

// Reads a whole file. Throws ParquetError naming the file and what it cannot read.
Table read_file(const std::string& path);
// The same from bytes in memory (`where` names them in errors).
Table read_bytes(const std::string& bytes, const std::string& where);

}  // namespace avaloha::parquet
