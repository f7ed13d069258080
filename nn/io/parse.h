// nn/io/parse.h — the one way numbers are read from text the user controls (command-line
// options, checkpoint metadata, numbers in file names): the whole token must be the
// number, it must be finite, an integer must be whole and fit, and it must lie in its
// documented range. Each failure is a std::invalid_argument whose message starts with
// `what` and says what was wrong ("--iterations: 4294967296 is above the largest allowed
// value, 1000000"); callers add the file or map it to a usage error.
#pragma once

#include <string>

namespace nn {

// An integer in [lo, hi]; no sign for lo >= 0 other than '+', no fraction, no exponent.
long long parse_integer(const std::string& text, long long lo, long long hi, const std::string& what);
// A finite number in [lo, hi] (decimal or exponent form; "inf" and "nan" are refused).
double parse_number(const std::string& text, double lo, double hi, const std::string& what);

}  // namespace nn
