// Inputs the fuzz targets (tests/fuzz, make fuzz) found, kept as regression tests. The
// files are in tests/fuzz/regressions/; each test says what the input did before it
// was fixed.
#include <catch2/catch.hpp>

#include <chrono>
#include <string>

#include "nn/io/io.h"
#include "nn/io/safetensors.h"
#include "smpl/render/render.h"

using render::Image;

namespace {

const std::string kDir = "tests/fuzz/regressions/";

void put_be32(std::string& s, size_t at, uint32_t v) {
  for (int i = 0; i < 4; ++i) s[at + size_t(i)] = char(uint8_t(v >> (24 - 8 * i)));
}

void put_be16(std::string& s, size_t at, uint16_t v) {
  s[at] = char(uint8_t(v >> 8));
  s[at + 1] = char(uint8_t(v));
}

// The offset of the JPEG's SOF0 marker (FF C0); its height and width follow at +5, +7.
size_t sof0(const std::string& jpeg) {
  const size_t at = jpeg.find("\xFF\xC0");
  REQUIRE(at != std::string::npos);
  return at;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

// fuzz_png timeout: a 4 x 4 PNG whose IDAT chunk declares 0x62000029 (1.6 GB) bytes.
// stb_image 2.27 reallocated its IDAT buffer to that size before finding the data
// missing: 3.5 s and 1.6 GB under ASan.
TEST_CASE("PNG whose IDAT chunk runs past the end is rejected before decoding", "[render][fuzz]") {
  const std::string path = kDir + "png_idat_length_past_end.png";
  const auto t0 = std::chrono::steady_clock::now();
  CHECK_THROWS_AS(Image::load(path), nn::IoError);
  CHECK_THROWS_WITH(Image::load(path), Catch::StartsWith(path + ": corrupt PNG: chunk IDAT at byte 33 declares 1644167209 bytes"));
  CHECK(seconds_since(t0) < 1.0);
}

// A PNG header declaring far more pixels than its IDAT data can inflate to: stb
// allocated the whole inflated size (here 48 MB) before inflating.
TEST_CASE("PNG declaring more pixels than its data can hold is rejected", "[render][fuzz]") {
  Image im(16, 16, render::Color{10, 200, 30});
  std::string png = im.encode_png();
  REQUIRE(png.compare(12, 4, "IHDR") == 0);
  CHECK(Image::decode(png, "ok.png").pixels == im.pixels);
  put_be32(png, 16, 4000);  // width (stb does not check the CRC)
  put_be32(png, 20, 4000);  // height
  CHECK_THROWS_WITH(Image::decode(png, "big.png"),
                    Catch::StartsWith("big.png: corrupt PNG: ") && Catch::Contains("cannot hold the 48000000 bytes of pixels"));
  // Truncated inside a chunk.
  const std::string good = im.encode_png();
  CHECK_THROWS_WITH(Image::decode(good.substr(0, 50), "cut.png"), Catch::StartsWith("cut.png: corrupt PNG: chunk IDAT at byte 33"));
  // Bytes after IEND are ignored, as before.
  CHECK(Image::decode(good + "trailing junk", "tail.png").pixels == im.pixels);
}

// A 613-byte baseline JPEG (16 x 16 grey, from stb_image_write) with its SOF0 patched to
// 9000 x 7000: stb decoded all 63 megapixels from zero bits (1.7 s and 190 MB in a
// release build, 10 s under ASan).
TEST_CASE("JPEG declaring more pixels than its bytes can hold is rejected", "[render][fuzz]") {
  const std::string path = kDir + "jpeg_9000x7000_in_613_bytes.jpg";
  const auto t0 = std::chrono::steady_clock::now();
  CHECK_THROWS_WITH(Image::load(path), Catch::StartsWith(path + ": corrupt JPEG: 613 bytes cannot hold a 9000x7000 image"));
  CHECK(seconds_since(t0) < 1.0);

  std::string jpeg = nn::read_file(path);
  const size_t sof = sof0(jpeg);
  put_be16(jpeg, sof + 5, 16);  // the size it was encoded at decodes
  put_be16(jpeg, sof + 7, 16);
  const Image im = Image::decode(jpeg, "ok.jpg");
  CHECK(im.width == 16);
  CHECK(im.height == 16);
  CHECK(int(im.at(7, 7).r) == Approx(128).margin(2));
  put_be16(jpeg, sof + 5, 8000);  // 72 megapixels: over the limit whatever the data
  put_be16(jpeg, sof + 7, 9000);
  CHECK_THROWS_WITH(Image::decode(jpeg, "huge.jpg"), Catch::StartsWith("huge.jpg: image too large (9000x8000; at most 64 megapixels"));
}

// fuzz_png crash: a PNG header declaring 4211080959 x 4294901837 pixels. The check
// above computed the declared size in a double and converted it to uint64_t for its
// message: undefined (UBSan: "outside the range of representable values").
TEST_CASE("PNG declaring a size beyond 64 bits of bytes is rejected", "[render][fuzz]") {
  const std::string path = kDir + "png_ihdr_huge_size.png";
  CHECK_THROWS_WITH(Image::load(path), Catch::StartsWith(path + ": corrupt PNG: 41 bytes of compressed pixel data cannot hold the 54258") &&
                                           Catch::EndsWith(" bytes of pixels the header declares"));
}

// fuzz_png crash (minimised to 9 bytes): FF D8, then a DHT whose 16 code counts add up
// to 333. stb_image 2.27's stbi__build_huffman wrote one code size per code into its
// 257-entry table: an out-of-bounds write (UBSan: index 257 out of bounds), reached
// already by stbi_info_from_memory.
TEST_CASE("JPEG Huffman table with more than 256 codes is rejected", "[render][fuzz]") {
  const std::string path = kDir + "jpeg_dht_333_codes.jpg";
  CHECK(nn::read_file(path) == std::string("\xFF\xD8\xFF\xC4\x01\x01\x00\xFF\x4E", 9));
  CHECK_THROWS_WITH(Image::load(path), path + ": corrupt JPEG: Huffman table at byte 6 declares 333 codes (at most 256)");
  // The same table after the frame header, between the SOS and the EOI of a valid file.
  std::string jpeg = nn::read_file(kDir + "jpeg_9000x7000_in_613_bytes.jpg");
  const size_t sof = sof0(jpeg);
  put_be16(jpeg, sof + 5, 16);
  put_be16(jpeg, sof + 7, 16);
  REQUIRE(jpeg.compare(jpeg.size() - 2, 2, "\xFF\xD9") == 0);
  const std::string dht("\xFF\xC4\x00\x13\x00\xFF\x4E\0\0\0\0\0\0\0\0\0\0\0\0\0\0", 21);
  CHECK_NOTHROW(Image::decode(jpeg + dht, "after_eoi.jpg"));  // stb stops at EOI
  const std::string bad = jpeg.substr(0, jpeg.size() - 2) + dht + "\xFF\xD9";
  CHECK_THROWS_WITH(Image::decode(bad, "mid.jpg"),
                    Catch::StartsWith("mid.jpg: corrupt JPEG: Huffman table at byte 615 declares 333 codes"));
}

// fuzz_png finding (stb_image 2.27): a 4 x 1 PNG whose first IDAT chunk is empty, after a
// chunk of unknown type. stbi__getn copied its 0 bytes to the still-null image-data buffer
// (UBSan: "null pointer passed as argument 1" of memcpy). check_png_chunks rejects it.
TEST_CASE("PNG with an empty first IDAT chunk is rejected", "[render][fuzz]") {
  const std::string path = kDir + "png_empty_first_idat.png";
  CHECK_THROWS_WITH(Image::load(path), path + ": corrupt PNG: empty IDAT chunk at byte 86 before any pixel data");
}

TEST_CASE("Image::decode reads only PNG and JPEG", "[render][fuzz]") {
  // A valid 1 x 1 24-bit BMP, which stb_image would read.
  std::string bmp("BM", 2);
  bmp += std::string(52, '\0');
  bmp += std::string("\x80\x80\x80\0", 4);
  put_be32(bmp, 2, 0), bmp[2] = char(58);  // file size 58, little endian
  bmp[10] = char(54), bmp[14] = char(40), bmp[18] = char(1), bmp[22] = char(1), bmp[26] = char(1), bmp[28] = char(24);
  CHECK_THROWS_WITH(Image::decode(bmp, "frame.bmp"), "frame.bmp: cannot decode image: not a PNG or JPEG file");
  CHECK_THROWS_WITH(Image::decode("", "empty.png"), "empty.png: cannot decode image: the file is empty (0 bytes)");
}

// NOT FIXED (in stb_image 2.27, nn/io/stb_impl.cpp): a 465-byte 16 x 16 baseline JPEG
// whose scan reaches EOI before its last block. stbi__jpeg_decode_block's fast-AC path
// takes more bits than are buffered (code_bits goes negative), and the next
// stbi__grow_buffer_unsafe shifts by 33 (UBSan: "shift exponent 33 is too large").
// stb_image 2.28 returns "Combined length longer than code bits available" there. This
// file also has no DQT, so the structure check in render::Image::decode now rejects it
// before stb (its scan would use an undefined quantisation table); a scan ending early in
// a file with all its tables still reaches stb, so this checks only that the file is read
// or rejected with IoError. (The sanitizer builds leave stb's shift and overflow checks
// off: see STB_NO_UBSAN in the Makefile.)
TEST_CASE("JPEG scan ending inside a block is read or rejected", "[render][fuzz]") {
  const std::string path = kDir + "jpeg_fast_ac_past_marker.jpg";
  try {
    const Image im = Image::load(path);
    CHECK(im.width == 16);
    CHECK(im.height == 16);
  } catch (const nn::IoError& e) {
    CHECK_THAT(e.what(), Catch::StartsWith(path + ": "));
  }
}

// Found by fuzz_safetensors (fixed in SafeTensors::from_bytes: ranges checked before any
// conversion, the byte count of a shape computed in double). Each file is an 8-byte
// header length and a one-tensor JSON header, and each must be rejected with IoError:
//   shape [1e30]           was int64_t(v) of a double out of range
//   data_offsets [0, 1e30] was size_t(en) of a double out of range
//   shape [1e12, 1e12]     was Entry::numel() overflowing int64_t
TEST_CASE("safetensors headers with out-of-range numbers are rejected", "[safetensors][fuzz]") {
  const char* names[] = {"safetensors_shape_1e30.safetensors", "safetensors_offsets_1e30.safetensors",
                         "safetensors_numel_overflow.safetensors"};
  const char* why[] = {"has a bad shape", "lies beyond the end of the file", "its shape needs"};
  for (int i = 0; i < 3; ++i) {
    INFO(names[i]);
    CHECK_THROWS_WITH(nn::SafeTensors::load(kDir + names[i]), Catch::Contains(why[i]));
  }
}
