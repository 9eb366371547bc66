// JSON for decoded messages: bigint (int64, uint64, MCAP times) as decimal strings, typed
// arrays (uint8[], float64[] fields) as plain arrays, so Python compares them as values.
export function toJson(value) {
  return JSON.stringify(value, (_key, v) => {
    if (typeof v === "bigint") return v.toString();
    if (ArrayBuffer.isView(v)) return Array.from(v, (x) => (typeof x === "bigint" ? x.toString() : x));
    return v;
  });
}
