// The strict number parser (one row per way a number can be wrong) and the safetensors
// checksum (recorded on save, checked on load, required where only our files belong).
#include <catch2/catch.hpp>

#include "nn/io/io.h"
#include "nn/io/parse.h"
#include "nn/io/safetensors.h"

TEST_CASE("numbers from the user are parsed strictly, with the range in the message", "[io][parse]") {
  CHECK(nn::parse_integer("42", 0, 100, "--n") == 42);
  CHECK(nn::parse_integer("+7", 0, 100, "--n") == 7);
  CHECK(nn::parse_integer("-3", -5, 5, "--n") == -3);
  CHECK(nn::parse_number("1.5e-3", 0, 1, "--lr") == Approx(1.5e-3));
  struct Row {
    const char* text;
    bool integer;
    const char* expect;
  };
  const Row rows[] = {
      {"4294967296", true, "4294967296 is above the largest allowed value, 1000000"},
      {"99999999999999999999999", true, "out of range"},
      {"-1", true, "below the smallest allowed value, 0"},
      {"1.5", true, "expected a whole number, got \"1.5\""},
      {"1e3", true, "expected a whole number"},
      {"12abc", true, "expected a whole number"},
      {"", true, "got nothing"},
      {" 5", true, "expected a whole number"},
      {"nan", false, "expected a number, got \"nan\""},
      {"inf", false, "expected a number"},
      {"1e400", false, "out of range"},
      {"3e38x", false, "expected a number"},
      {"2000000", false, "above the largest allowed value, 1e+06"},
  };
  for (const Row& r : rows) {
    INFO(r.text);
    if (r.integer)
      CHECK_THROWS_WITH(nn::parse_integer(r.text, 0, 1000000, "--n"), Catch::StartsWith("--n: ") && Catch::Contains(r.expect));
    else
      CHECK_THROWS_WITH(nn::parse_number(r.text, 0, 1e6, "--x"), Catch::StartsWith("--x: ") && Catch::Contains(r.expect));
  }
}

TEST_CASE("safetensors files carry a checksum of their data, checked on load", "[io][safetensors]") {
  nn::make_dirs("build/test_parse");
  nn::SafeTensors st;
  const float v[4] = {1, 2, 3, 4};
  st.add_f32("w", {4}, v);
  st.metadata["note"] = "x";
  st.save("build/test_parse/ok.safetensors");
  const nn::SafeTensors r = nn::SafeTensors::load("build/test_parse/ok.safetensors");
  CHECK(r.has_checksum());
  CHECK_NOTHROW(r.require_checksum());
  CHECK(r.read_f32("w")[3] == 4);
  std::string bytes = nn::read_file("build/test_parse/ok.safetensors");
  bytes[bytes.size() - 3] ^= 1;  // a flipped bit in the last value
  CHECK_THROWS_WITH(nn::SafeTensors::from_bytes(bytes, "flipped.safetensors"), Catch::Contains("flipped.safetensors: checksum mismatch"));
  // A file without one (another tool's) loads, and is refused where it must be ours.
  std::string js = "{\"w\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]}}";
  while (js.size() % 8) js += ' ';
  std::string raw(8, '\0');
  raw[0] = char(js.size());
  raw += js + std::string(4, '\0');
  const nn::SafeTensors foreign = nn::SafeTensors::from_bytes(raw, "torch.safetensors");
  CHECK_FALSE(foreign.has_checksum());
  CHECK_THROWS_WITH(foreign.require_checksum(), Catch::Contains("torch.safetensors: no checksum"));
}
