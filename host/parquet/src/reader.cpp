// The reader: any file of flat or list columns of the supported types, as pyarrow (or this
// writer) writes them; what it cannot read is named (the column, the encoding, the codec).
#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "bytes.hpp"

namespace avaloha::parquet {

namespace fmt = avaloha::parquet::format;
using namespace detail;

namespace {

// A Thrift enum field holds whatever number the file had; only a value the format defines may
// be loaded as the enum (anything else is undefined behaviour), so each field the reader uses is
// checked as its raw number first.
template <class E>
void check_enum(const E& e, const std::map<int, const char*>& names, const std::string& what,
                const char* field) {
  static_assert(sizeof(E) == sizeof(int));
  int v = 0;
  std::memcpy(&v, &e, sizeof v);
  if (!names.count(v))
    throw ParquetError(what + ": " + field + " " + std::to_string(v) +
                       " is not one the Parquet format defines");
}

void check_enums(const fmt::FileMetaData& m, const std::string& where) {
  for (const auto& e : m.schema) {
    check_enum(e.type, fmt::_Type_VALUES_TO_NAMES, where + " schema '" + e.name + "'", "type");
    check_enum(e.repetition_type, fmt::_FieldRepetitionType_VALUES_TO_NAMES,
               where + " schema '" + e.name + "'", "repetition");
    check_enum(e.converted_type, fmt::_ConvertedType_VALUES_TO_NAMES,
               where + " schema '" + e.name + "'", "converted type");
  }
  for (const auto& g : m.row_groups)
    for (const auto& c : g.columns)
      check_enum(c.meta_data.codec, fmt::_CompressionCodec_VALUES_TO_NAMES, where, "codec");
}

void check_enums(const fmt::PageHeader& h, const std::string& what) {
  check_enum(h.type, fmt::_PageType_VALUES_TO_NAMES, what, "page type");
  const auto& enc = fmt::_Encoding_VALUES_TO_NAMES;
  check_enum(h.data_page_header.encoding, enc, what, "encoding");
  check_enum(h.data_page_header.definition_level_encoding, enc, what, "level encoding");
  check_enum(h.data_page_header.repetition_level_encoding, enc, what, "level encoding");
  check_enum(h.dictionary_page_header.encoding, enc, what, "encoding");
  check_enum(h.data_page_header_v2.encoding, enc, what, "encoding");
}

// A leaf of the schema as a column: its levels and where a list's elements are defined.
struct Leaf {
  Column column;
  fmt::Type::type type;
  int max_def = 0, max_rep = 0;
  int list_def = 0;  // a list column: the def level at which its repeated group exists
  // A list of lists (read flattened): the def levels that mean an empty list at some level;
  // any other below max_def is a null, which is refused.
  std::vector<int> empty_defs;
  std::vector<std::string> path;
};

Physical physical_of(fmt::Type::type t, const std::string& what) {
  switch (t) {
    case fmt::Type::BOOLEAN:
      return Physical::kBoolean;
    case fmt::Type::INT32:
      return Physical::kInt32;
    case fmt::Type::INT64:
      return Physical::kInt64;
    case fmt::Type::FLOAT:
      return Physical::kFloat;
    case fmt::Type::DOUBLE:
      return Physical::kDouble;
    case fmt::Type::BYTE_ARRAY:
      return Physical::kByteArray;
    default:
      throw ParquetError(
          what + ": physical type " + fmt::to_string(t) +
          " is not read here (boolean, int32, int64, float, double, byte_array are)");
  }
}

// The columns: top-level primitives and top-level lists of primitives (three-level, or the legacy
// two-level repeated primitive). Anything deeper is named and refused.
std::vector<Leaf> leaves(const std::vector<fmt::SchemaElement>& s, const std::string& where) {
  if (s.empty() || !s[0].__isset.num_children)
    throw ParquetError(where + ": a schema with no root");
  std::vector<Leaf> out;
  std::size_t i = 1;
  auto rep_of = [](const fmt::SchemaElement& e) {
    return e.__isset.repetition_type ? e.repetition_type : fmt::FieldRepetitionType::REQUIRED;
  };
  for (int top = 0; top < s[0].num_children; ++top) {
    if (i >= s.size()) throw ParquetError(where + ": the schema ends early");
    const fmt::SchemaElement& e = s[i];
    const std::string what = where + ": column '" + e.name + "'";
    Leaf leaf;
    leaf.column.name = e.name;
    leaf.path = {e.name};
    int def = rep_of(e) != fmt::FieldRepetitionType::REQUIRED ? 1 : 0;
    int rep = rep_of(e) == fmt::FieldRepetitionType::REPEATED ? 1 : 0;
    const fmt::SchemaElement* prim = &e;
    if (e.__isset.num_children && e.num_children > 0) {
      // A list: group (LIST) { repeated group list { element } } or { repeated element }.
      if (e.num_children != 1 || rep != 0 || i + 1 >= s.size())
        throw ParquetError(what + ": a nested group that is not a list is not read here");
      const fmt::SchemaElement& mid = s[i + 1];
      if (rep_of(mid) != fmt::FieldRepetitionType::REPEATED)
        throw ParquetError(what + ": a group whose child is not repeated is not read here");
      ++def;
      rep = 1;
      leaf.list_def = def;
      leaf.path.push_back(mid.name);
      if (mid.__isset.num_children && mid.num_children > 0) {
        if (mid.num_children != 1 || i + 2 >= s.size())
          throw ParquetError(what + ": a list of structs is not read here");
        // Lists of lists (three-level at every level: optional group, repeated group): read
        // flattened, each row's values in order.
        leaf.empty_defs.push_back(leaf.list_def - 1);
        while (s[i + 2].__isset.num_children && s[i + 2].num_children > 0) {
          const fmt::SchemaElement& g = s[i + 2];
          if (g.num_children != 1 || i + 4 >= s.size() ||
              rep_of(s[i + 3]) != fmt::FieldRepetitionType::REPEATED ||
              !s[i + 3].__isset.num_children || s[i + 3].num_children != 1 || rep > 7)
            throw ParquetError(what + ": a list of structs is not read here");
          if (rep_of(g) == fmt::FieldRepetitionType::OPTIONAL) ++def;
          leaf.empty_defs.push_back(def);
          ++def;
          ++rep;
          leaf.path.push_back(g.name);
          leaf.path.push_back(s[i + 3].name);
          i += 2;
        }
        prim = &s[i + 2];
        if (rep_of(*prim) == fmt::FieldRepetitionType::REPEATED)
          throw ParquetError(what + ": a list of lists is not read here");
        if (rep_of(*prim) == fmt::FieldRepetitionType::OPTIONAL) ++def;
        leaf.path.push_back(prim->name);
        i += 3;
      } else {
        prim = &mid;  // legacy: the repeated primitive is the element
        i += 2;
      }
      leaf.column.list = true;
    } else {
      if (rep == 1) {
        leaf.column.list = true;  // a bare repeated primitive: a list of it
        leaf.list_def = def;
      }
      ++i;
    }
    if (!prim->__isset.type) throw ParquetError(what + ": a leaf without a type");
    leaf.type = prim->type;
    leaf.column.type = physical_of(prim->type, what);
    leaf.column.utf8 =
        (prim->__isset.converted_type && prim->converted_type == fmt::ConvertedType::UTF8) ||
        (prim->__isset.logicalType && prim->logicalType.__isset.STRING);
    leaf.max_def = def;
    leaf.max_rep = rep;
    out.push_back(leaf);
  }
  return out;
}

// `count` PLAIN values of a leaf's type from `in` into `v`.
// `count` fixed-size little-endian values of type T appended to `out`.
template <class T, class Out>
void append_le(std::string_view in, std::size_t count, std::vector<Out>& out,
               const std::string& what) {
  if (count > in.size() / sizeof(T)) throw ParquetError(what + ": the values end early");
  for (std::size_t i = 0; i < count; ++i) {
    T x;
    std::memcpy(&x, in.data() + sizeof(T) * i, sizeof(T));
    out.push_back(static_cast<Out>(x));
  }
}

void read_plain(std::string_view in, const Leaf& leaf, std::size_t count, ColumnValues& v,
                const std::string& what) {
  auto need = [&](std::size_t n) {
    if (n > in.size()) throw ParquetError(what + ": the values end early");
  };
  switch (leaf.type) {
    case fmt::Type::BOOLEAN:
      need((count + 7) / 8);
      for (std::size_t i = 0; i < count; ++i)
        v.ints.push_back((static_cast<std::uint8_t>(in[i / 8]) >> (i % 8)) & 1);
      return;
    case fmt::Type::INT32:
      return append_le<std::int32_t>(in, count, v.ints, what);
    case fmt::Type::INT64:
      return append_le<std::int64_t>(in, count, v.ints, what);
    case fmt::Type::FLOAT:
      return append_le<float>(in, count, v.reals, what);
    case fmt::Type::DOUBLE:
      return append_le<double>(in, count, v.reals, what);
    case fmt::Type::BYTE_ARRAY: {
      std::size_t pos = 0;
      for (std::size_t i = 0; i < count; ++i) {
        if (in.size() - pos < 4) throw ParquetError(what + ": the values end early");
        std::uint32_t n;
        std::memcpy(&n, in.data() + pos, 4);
        pos += 4;
        if (n > in.size() - pos) throw ParquetError(what + ": the values end early");
        v.texts.emplace_back(in.substr(pos, n));
        pos += n;
      }
      return;
    }
    default:
      throw ParquetError(what + ": physical type " + fmt::to_string(leaf.type) +
                         " is not read here");
  }
}

// One column chunk's pages into `out` (values and, for a list, row offsets).
void read_chunk(std::string_view file, const fmt::ColumnChunk& cc, const Leaf& leaf,
                std::int64_t rows, ColumnValues& out, const std::string& what) {
  if (!cc.__isset.meta_data) throw ParquetError(what + ": a column chunk without metadata");
  if (cc.__isset.file_path && !cc.file_path.empty())
    throw ParquetError(what + ": a column chunk in another file (" + cc.file_path + ")");
  const fmt::ColumnMetaData& md = cc.meta_data;
  std::size_t pos = static_cast<std::size_t>(
      md.__isset.dictionary_page_offset && md.dictionary_page_offset > 0 ? md.dictionary_page_offset
                                                                         : md.data_page_offset);
  if (md.data_page_offset < 0 || pos >= file.size())
    throw ParquetError(what + ": a page offset outside the file");
  ColumnValues dict;
  bool have_dict = false;
  std::int64_t seen = 0, rows_seen = 0;
  while (seen < md.num_values) {
    const auto h = deserialize<fmt::PageHeader>(file, pos, what + " page header");
    check_enums(h, what);
    if (h.compressed_page_size < 0 ||
        static_cast<std::size_t>(h.compressed_page_size) > file.size() - pos ||
        h.uncompressed_page_size < 0)
      throw ParquetError(what + ": a page larger than the file");
    const std::string_view data =
        file.substr(pos, static_cast<std::size_t>(h.compressed_page_size));
    pos += static_cast<std::size_t>(h.compressed_page_size);
    if (h.type == fmt::PageType::DICTIONARY_PAGE) {
      if (!h.__isset.dictionary_page_header || h.dictionary_page_header.num_values < 0)
        throw ParquetError(what + ": a dictionary page without its header");
      const std::string raw =
          decompress(data, md.codec, static_cast<std::size_t>(h.uncompressed_page_size), what);
      dict = ColumnValues{};
      read_plain(raw, leaf, static_cast<std::size_t>(h.dictionary_page_header.num_values), dict,
                 what + " dictionary");
      have_dict = true;
      continue;
    }
    if (h.type == fmt::PageType::INDEX_PAGE) continue;
    std::int32_t n = 0;
    fmt::Encoding::type encoding;
    std::string_view rep_bytes, def_bytes, values;
    std::string raw;
    if (h.type == fmt::PageType::DATA_PAGE) {
      if (!h.__isset.data_page_header)
        throw ParquetError(what + ": a data page without its header");
      const auto& dp = h.data_page_header;
      n = dp.num_values;
      encoding = dp.encoding;
      raw = decompress(data, md.codec, static_cast<std::size_t>(h.uncompressed_page_size), what);
      std::string_view rest(raw);
      auto take_levels = [&](int max, fmt::Encoding::type e, std::string_view& into) {
        if (max == 0) return;
        if (e != fmt::Encoding::RLE)
          throw ParquetError(what + ": levels in encoding " + fmt::to_string(e) +
                             " are not read here (RLE is)");
        if (rest.size() < 4) throw ParquetError(what + ": the levels end early");
        std::uint32_t len;
        std::memcpy(&len, rest.data(), 4);
        if (len > rest.size() - 4) throw ParquetError(what + ": the levels end early");
        into = rest.substr(4, len);
        rest.remove_prefix(4 + len);
      };
      take_levels(leaf.max_rep, dp.repetition_level_encoding, rep_bytes);
      take_levels(leaf.max_def, dp.definition_level_encoding, def_bytes);
      values = rest;
    } else if (h.type == fmt::PageType::DATA_PAGE_V2) {
      if (!h.__isset.data_page_header_v2)
        throw ParquetError(what + ": a v2 data page without its header");
      const auto& dp = h.data_page_header_v2;
      n = dp.num_values;
      encoding = dp.encoding;
      const auto rl = static_cast<std::size_t>(dp.repetition_levels_byte_length);
      const auto dl = static_cast<std::size_t>(dp.definition_levels_byte_length);
      if (dp.repetition_levels_byte_length < 0 || dp.definition_levels_byte_length < 0 ||
          rl + dl > data.size())
        throw ParquetError(what + ": the levels end early");
      rep_bytes = data.substr(0, rl);
      def_bytes = data.substr(rl, dl);
      const std::string_view body = data.substr(rl + dl);
      const bool packed = !dp.__isset.is_compressed || dp.is_compressed;
      const std::size_t body_size =
          static_cast<std::size_t>(h.uncompressed_page_size) -
          std::min(rl + dl, static_cast<std::size_t>(h.uncompressed_page_size));
      raw = packed ? decompress(body, md.codec, body_size, what) : std::string(body);
      values = raw;
    } else {
      throw ParquetError(what + ": page type " + fmt::to_string(h.type) + " is not read here");
    }
    if (n < 0 || seen + n > md.num_values)
      throw ParquetError(what + ": more values than the chunk says");
    // What a page's levels and values take in memory follows from its count, which the file
    // claims: 16 M entries a page is far above what any writer puts in one (pyarrow: 20 000 rows).
    if (n > (1 << 24))
      throw ParquetError(what + ": a page of " + std::to_string(n) +
                         " values (more than 16 M in one page is not read here)");
    const auto count = static_cast<std::size_t>(n);
    const auto rep =
        leaf.max_rep ? decode_hybrid(rep_bytes, bit_width(static_cast<std::uint64_t>(leaf.max_rep)),
                                     count, what + " repetition levels")
                     : std::vector<std::uint32_t>(count, 0);
    const auto def =
        leaf.max_def ? decode_hybrid(def_bytes, bit_width(static_cast<std::uint64_t>(leaf.max_def)),
                                     count, what + " definition levels")
                     : std::vector<std::uint32_t>(count, 0);
    std::size_t present = 0;
    for (std::size_t k = 0; k < count; ++k) {
      if (def[k] > static_cast<std::uint32_t>(leaf.max_def))
        throw ParquetError(what + ": a definition level above its maximum");
      present += def[k] == static_cast<std::uint32_t>(leaf.max_def);
    }
    ColumnValues page_values;
    if (encoding == fmt::Encoding::PLAIN) {
      read_plain(values, leaf, present, page_values, what);
    } else if (encoding == fmt::Encoding::RLE_DICTIONARY ||
               encoding == fmt::Encoding::PLAIN_DICTIONARY) {
      if (!have_dict) throw ParquetError(what + ": dictionary indices without a dictionary page");
      if (values.empty() && present > 0) throw ParquetError(what + ": the values end early");
      const int w = present ? static_cast<std::uint8_t>(values[0]) : 0;
      const auto idx =
          present ? decode_hybrid(values.substr(1), w, present, what + " dictionary indices")
                  : std::vector<std::uint32_t>{};
      const std::size_t dict_size = dict.size();
      for (const auto i : idx) {
        if (i >= dict_size) throw ParquetError(what + ": a dictionary index past the dictionary");
        if (!dict.ints.empty()) page_values.ints.push_back(dict.ints[i]);
        if (!dict.reals.empty()) page_values.reals.push_back(dict.reals[i]);
        if (!dict.texts.empty()) page_values.texts.push_back(dict.texts[i]);
      }
    } else {
      throw ParquetError(what + ": values in encoding " + fmt::to_string(encoding) +
                         " are not read here (PLAIN and the dictionary encodings are)");
    }
    // Levels into rows: a scalar's every entry a row (a null is refused: LeRobot's columns have
    // none); a list's rep level 0 starts a row, def below the list's level an empty list.
    std::size_t vi = 0;
    for (std::size_t k = 0; k < count; ++k) {
      const bool value = def[k] == static_cast<std::uint32_t>(leaf.max_def);
      if (leaf.column.list) {
        if (rep[k] == 0) {
          out.offsets.push_back(static_cast<std::int64_t>(out.size()));
          ++rows_seen;
        }
        const bool empty_inner = std::find(leaf.empty_defs.begin(), leaf.empty_defs.end(),
                                           static_cast<int>(def[k])) != leaf.empty_defs.end();
        if (!value && def[k] >= static_cast<std::uint32_t>(leaf.list_def) &&
            !(leaf.max_rep > 1 && empty_inner))
          throw ParquetError(what + ": a null element in a list is not read here");
      } else {
        if (!value) throw ParquetError(what + ": a null value is not read here");
        ++rows_seen;
      }
      if (!value) continue;
      if (!page_values.ints.empty()) out.ints.push_back(page_values.ints[vi]);
      if (!page_values.reals.empty()) out.reals.push_back(page_values.reals[vi]);
      if (!page_values.texts.empty()) out.texts.push_back(page_values.texts[vi]);
      ++vi;
    }
    seen += n;
  }
  if (rows_seen != rows)
    throw ParquetError(what + ": " + std::to_string(rows_seen) + " rows where the row group has " +
                       std::to_string(rows));
}

}  // namespace

Table read_bytes(const std::string& bytes, const std::string& where) {
  const std::string_view f(bytes);
  if (f.size() < 12 || f.substr(0, 4) != "PAR1" || f.substr(f.size() - 4) != "PAR1")
    throw ParquetError(where + " is not a Parquet file (no PAR1 at both ends)");
  std::uint32_t footer = 0;
  std::memcpy(&footer, f.data() + f.size() - 8, 4);
  if (footer > f.size() - 12) throw ParquetError(where + ": a footer larger than the file");
  std::size_t pos = f.size() - 8 - footer;
  const auto meta =
      deserialize<fmt::FileMetaData>(f.substr(0, f.size() - 8), pos, where + " footer");
  check_enums(meta, where);
  Table t;
  const auto cols = leaves(meta.schema, where);
  for (const auto& l : cols)
    t.columns.push_back(l.column);
  t.values.resize(cols.size());
  for (auto& v : t.values)
    v.offsets.clear();
  if (meta.num_rows < 0) throw ParquetError(where + ": a negative row count");
  for (std::size_t g = 0; g < meta.row_groups.size(); ++g) {
    const auto& rg = meta.row_groups[g];
    if (rg.columns.size() != cols.size())
      throw ParquetError(where + " row group " + std::to_string(g) + ": " +
                         std::to_string(rg.columns.size()) + " column chunks for " +
                         std::to_string(cols.size()) + " columns");
    for (std::size_t c = 0; c < cols.size(); ++c)
      read_chunk(
          f, rg.columns[c], cols[c], rg.num_rows, t.values[c],
          where + " row group " + std::to_string(g) + " column '" + cols[c].column.name + "'");
    t.rows += rg.num_rows;
    t.row_groups.push_back(rg.num_rows);
  }
  if (t.rows != meta.num_rows)
    throw ParquetError(where + ": the row groups hold " + std::to_string(t.rows) +
                       " rows, the footer says " + std::to_string(meta.num_rows));
  for (std::size_t c = 0; c < cols.size(); ++c)
    if (cols[c].column.list)
      t.values[c].offsets.push_back(static_cast<std::int64_t>(t.values[c].size()));
  for (const auto& kv : meta.key_value_metadata)
    t.metadata.emplace_back(kv.key, kv.value);
  return t;
}

Table read_file(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) throw ParquetError(path + " is not a file");
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  if (!in && !in.eof()) throw ParquetError("cannot read " + path);
  return read_bytes(bytes, path);
}

}  // namespace avaloha::parquet
