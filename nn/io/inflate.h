// nn/io/inflate.h — a DEFLATE decoder (RFC 1951), for gzip targets and .npz entries.
// Written here because stb_image's decoder (Debian 12, 2.27) fails valid streams whose
// last codes sit in their final 16 bits once the input runs out (PNG hides it: a
// checksum follows the stream there), and so that every reader shares one decoder.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace nn {

// Decodes a raw DEFLATE stream. size_hint: the expected output size (0: unknown);
// max_size: output beyond it is an error (a bomb or a corrupt size field).
// Throws IoError("SOURCE: corrupt deflate data: ...") on any malformed input, never
// reading outside [data, data + n). *consumed (if non-null) receives the bytes used.
std::string inflate_raw(const uint8_t* data, size_t n, size_t size_hint, const std::string& source, size_t* consumed = nullptr,
                        size_t max_size = size_t(1) << 34);

}  // namespace nn
