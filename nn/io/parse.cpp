#include "nn/io/parse.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <stdexcept>

#include "nn/io/io.h"

namespace nn {

namespace {

[[noreturn]] void fail(const std::string& what, const std::string& why) { throw std::invalid_argument(what + ": " + why); }

std::string quoted(const std::string& s) { return "\"" + (s.size() > 40 ? s.substr(0, 40) + "..." : s) + "\""; }

}  // namespace

long long parse_integer(const std::string& text, long long lo, long long hi, const std::string& what) {
  if (text.empty()) fail(what, "expected a whole number, got nothing");
  size_t i = text[0] == '+' || text[0] == '-' ? 1 : 0;
  if (i == text.size()) fail(what, "expected a whole number, got " + quoted(text));
  for (size_t k = i; k < text.size(); ++k)
    if (text[k] < '0' || text[k] > '9') fail(what, "expected a whole number, got " + quoted(text));
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(text.c_str(), &end, 10);
  if (errno == ERANGE) fail(what, text + " is out of range (at most " + std::to_string(hi) + ")");
  if (v < lo) fail(what, text + " is below the smallest allowed value, " + std::to_string(lo));
  if (v > hi) fail(what, text + " is above the largest allowed value, " + std::to_string(hi));
  return v;
}

double parse_number(const std::string& text, double lo, double hi, const std::string& what) {
  if (text.empty()) fail(what, "expected a number, got nothing");
  for (char c : text)
    if (!((c >= '0' && c <= '9') || c == '.' || c == '-' || c == '+' || c == 'e' || c == 'E'))
      fail(what, "expected a number, got " + quoted(text));
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(text.c_str(), &end);
  if (end != text.c_str() + text.size()) fail(what, "expected a number, got " + quoted(text));
  if (errno == ERANGE || !std::isfinite(v)) fail(what, text + " is out of range");
  if (v < lo) fail(what, number_text(v) + " is below the smallest allowed value, " + number_text(lo));
  if (v > hi) fail(what, number_text(v) + " is above the largest allowed value, " + number_text(hi));
  return v;
}

}  // namespace nn
