// JSON for decoded messages: bigint (int64, uint64, MCAP times) as decimal strings, NaN and
// infinities as "NaN" / "Infinity" / "-Infinity" (JSON has no such numbers), typed arrays
// (uint8[], float64[] fields) as plain arrays, so Python compares them as values.
function nonFinite(x) {
  return typeof x === "number" && !Number.isFinite(x) ? String(x) : x;
}
export function toJson(value) {
  return JSON.stringify(value, (_key, v) => {
    if (typeof v === "bigint") return v.toString();
    if (typeof v === "number") return nonFinite(v);
    if (ArrayBuffer.isView(v)) return Array.from(v, (x) => (typeof x === "bigint" ? x.toString() : nonFinite(x)));
    return v;
  });
}
