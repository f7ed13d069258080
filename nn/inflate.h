// nn/inflate.h — a DEFLATE decoder (RFC 1951), for gzip targets and .npz entries.
// Written here because stb_image's decoder rejects some valid streams (incomplete
// Huffman codes, as zlib and Python emit for sparse distance alphabets).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace nn {

// Decodes a raw DEFLATE stream. size_hint: the expected output size (0: unknown).
// Throws IoError("SOURCE: corrupt deflate data: ...") on any malformed input, never
// reading outside [data, data + n). *consumed (if non-null) receives the bytes used.
std::string inflate_raw(const uint8_t* data, size_t n, size_t size_hint, const std::string& source,
                        size_t* consumed = nullptr);

}  // namespace nn
