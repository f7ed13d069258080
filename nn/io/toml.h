// nn/io/toml.h — the subset of TOML that calibration files use (Pose2Sim's and Anipose's
// Calib.toml: one table per camera of numbers, strings, booleans and nested arrays), read
// into the project's JSON tree.
//
// Read: `[table]` headers (the whole text between the brackets is the name; arrays of
// tables, `[[...]]`, are refused), `key = value` lines (bare or "quoted" keys), values that
// are numbers (with `_` separators and a leading `+`), "basic" or 'literal' strings without
// escapes beyond JSON's, true / false, and arrays of these over as many lines as their
// brackets take (a comma after the last element allowed); `#` comments. Not read (refused with a message): inline tables, dates,
// multi-line strings, inf / nan. A key or table given twice is refused.
#pragma once

#include <string>

#include "nn/io/json.h"

namespace nn {

// An object: the keys before the first table, then each table as an object member, in
// file order. Throws json::Error naming source and line ("Calib.toml:4: ...").
json::Value parse_toml(const std::string& text, const std::string& source);

}  // namespace nn
