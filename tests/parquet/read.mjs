// Reads a Parquet file with hyparquet (an independent reader, test time only) and prints what it
// found as JSON: the schema's leaf types, the key-value metadata and every row (bigints as text).
import { readFileSync } from 'node:fs'
import { parquetMetadata, parquetReadObjects } from 'hyparquet'
import { compressors } from 'hyparquet-compressors'

const bytes = readFileSync(process.argv[2])
const file = bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength)
const metadata = parquetMetadata(file)
const rows = await parquetReadObjects({ file, compressors })
const schema = metadata.schema.slice(1).map((e) => ({
  name: e.name,
  type: e.type ?? null,
  repetition: e.repetition_type ?? null,
  converted: e.converted_type ?? null,
}))
const keyValue = (metadata.key_value_metadata ?? []).map((kv) => [kv.key, kv.value])
console.log(JSON.stringify({ num_rows: Number(metadata.num_rows), schema, keyValue, rows },
  (k, v) => (typeof v === 'bigint' ? v.toString() : v)))
