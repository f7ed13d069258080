#include "nn/io/json.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>

namespace json {

namespace {

constexpr int kMaxDepth = 512;

class Parser {
 public:
  Parser(const std::string& text, const std::string& source, bool nonfinite) : s_(text), src_(source), nonfinite_(nonfinite) {}

  Value document() {
    // A UTF-8 byte-order mark (Windows editors write one) is not part of the text.
    if (s_.compare(0, 3, "\xEF\xBB\xBF") == 0) pos_ = 3;
    // UTF-16 or UTF-32 (a byte-order mark FF FE / FE FF, or a zero byte in the first two:
    // JSON text never holds one), as Windows PowerShell's '>' and Notepad's "Unicode" write it.
    if (s_.compare(0, 2, "\xFF\xFE") == 0 || s_.compare(0, 2, "\xFE\xFF") == 0 || s_.find('\0') < 2)
      error("the text is UTF-16 or UTF-32, not UTF-8: save the file as UTF-8");
    skip_ws();
    if (at_end()) error(pos_ == 0 && s_.empty() ? "the file is empty (no JSON value)" : "no JSON value, only blanks");
    Value v = value(0);
    skip_ws();
    if (pos_ != s_.size()) error("unexpected text after the JSON value");
    return v;
  }

 private:
  const std::string& s_;
  const std::string& src_;
  bool nonfinite_;
  size_t pos_ = 0;

  [[noreturn]] void error(const std::string& what) const {
    size_t line = 1, col = 1;
    for (size_t i = 0; i < pos_ && i < s_.size(); ++i) {
      if (s_[i] == '\n') {
        ++line;
        col = 1;
      } else {
        ++col;
      }
    }
    throw Error(src_ + ":" + std::to_string(line) + ":" + std::to_string(col) + ": " + what);
  }

  bool at_end() const { return pos_ >= s_.size(); }
  char peek() const { return at_end() ? '\0' : s_[pos_]; }

  void skip_ws() {
    while (!at_end() && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r')) ++pos_;
  }

  void expect(char c) {
    if (peek() != c) error(std::string("expected '") + c + "'" + (at_end() ? " but the text ended" : ""));
    ++pos_;
  }

  void literal(const char* word) {
    const size_t n = std::strlen(word);
    if (s_.compare(pos_, n, word) != 0) error("invalid literal");
    pos_ += n;
  }

  Value value(int depth) {
    if (depth > kMaxDepth) error("nesting deeper than 512 levels");
    if (at_end()) error("expected a value but the text ended");
    switch (peek()) {
      case '{': return object(depth);
      case '[': return array(depth);
      case '"': return Value(string());
      case 't': literal("true"); return Value(true);
      case 'f': literal("false"); return Value(false);
      case 'n': literal("null"); return Value();
      case 'N':
        if (!nonfinite_) error("NaN is not valid JSON");
        literal("NaN");
        return Value(std::nan(""));
      case 'I':
        if (!nonfinite_) error("Infinity is not valid JSON");
        literal("Infinity");
        return Value(HUGE_VAL);
      default:
        if (nonfinite_ && s_.compare(pos_, 9, "-Infinity") == 0) {
          pos_ += 9;
          return Value(-HUGE_VAL);
        }
        return Value(number());
    }
  }

  Value object(int depth) {
    expect('{');
    Value v = Value::object();
    skip_ws();
    if (peek() == '}') {
      ++pos_;
      return v;
    }
    for (;;) {
      skip_ws();
      if (peek() != '"') error("expected a string key");
      const size_t key_at = pos_;
      std::string key = string();
      // A second value of a key would silently replace the first (a safetensors header
      // naming a tensor twice read one of them from the other's bytes): refused.
      if (v.find(key)) {
        pos_ = key_at;
        error("duplicate key \"" + key + "\"");
      }
      skip_ws();
      expect(':');
      skip_ws();
      v.set(key, value(depth + 1));
      skip_ws();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      expect('}');
      return v;
    }
  }

  Value array(int depth) {
    expect('[');
    Value v = Value::array();
    skip_ws();
    if (peek() == ']') {
      ++pos_;
      return v;
    }
    for (;;) {
      skip_ws();
      v.push_back(value(depth + 1));
      skip_ws();
      if (peek() == ',') {
        ++pos_;
        continue;
      }
      expect(']');
      return v;
    }
  }

  unsigned hex4() {
    if (pos_ + 4 > s_.size()) error("truncated \\u escape");
    unsigned v = 0;
    for (int i = 0; i < 4; ++i) {
      const char c = s_[pos_++];
      v <<= 4;
      if (c >= '0' && c <= '9')
        v |= unsigned(c - '0');
      else if (c >= 'a' && c <= 'f')
        v |= unsigned(c - 'a' + 10);
      else if (c >= 'A' && c <= 'F')
        v |= unsigned(c - 'A' + 10);
      else
        error("bad hex digit in \\u escape");
    }
    return v;
  }

  static void append_utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
      out += char(cp);
    } else if (cp < 0x800) {
      out += char(0xC0 | (cp >> 6));
      out += char(0x80 | (cp & 0x3F));
    } else if (cp < 0x10000) {
      out += char(0xE0 | (cp >> 12));
      out += char(0x80 | ((cp >> 6) & 0x3F));
      out += char(0x80 | (cp & 0x3F));
    } else {
      out += char(0xF0 | (cp >> 18));
      out += char(0x80 | ((cp >> 12) & 0x3F));
      out += char(0x80 | ((cp >> 6) & 0x3F));
      out += char(0x80 | (cp & 0x3F));
    }
  }

  std::string string() {
    expect('"');
    std::string out;
    for (;;) {
      if (at_end()) error("unterminated string");
      const char c = s_[pos_++];
      if (c == '"') return out;
      if (static_cast<unsigned char>(c) < 0x20) error("control character in string");
      if (c != '\\') {
        out += c;
        continue;
      }
      if (at_end()) error("unterminated string");
      const char e = s_[pos_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          unsigned cp = hex4();
          if (cp >= 0xD800 && cp < 0xDC00) {  // a surrogate pair
            if (pos_ + 2 > s_.size() || s_[pos_] != '\\' || s_[pos_ + 1] != 'u') error("unpaired surrogate in \\u escape");
            pos_ += 2;
            const unsigned lo = hex4();
            if (lo < 0xDC00 || lo >= 0xE000) error("unpaired surrogate in \\u escape");
            cp = 0x10000 + ((cp - 0xD800) << 10) + (lo - 0xDC00);
          } else if (cp >= 0xDC00 && cp < 0xE000) {
            error("unpaired surrogate in \\u escape");
          }
          append_utf8(out, cp);
          break;
        }
        default: error("invalid escape in string");
      }
    }
  }

  // Whether the JSON number s_[begin, end) (its syntax already checked) is below 1 in
  // magnitude: the power of ten of its first non-zero digit plus its exponent is negative.
  bool below_one(size_t begin, size_t end) const {
    size_t i = begin + (s_[begin] == '-' ? 1 : 0);
    long long lead = -1;  // the power of ten of the first non-zero digit, before the exponent
    if (s_[i] != '0') {
      while (i < end && s_[i] >= '0' && s_[i] <= '9') ++i, ++lead;
    } else {
      ++i;
      if (i < end && s_[i] == '.')
        for (++i; i < end && s_[i] == '0'; ++i) --lead;
    }
    while (i < end && s_[i] != 'e' && s_[i] != 'E') ++i;
    if (i == end) return lead < 0;
    ++i;
    const bool negative = s_[i] == '-';
    if (s_[i] == '+' || s_[i] == '-') ++i;
    long long exponent = 0;  // saturated: only its sign against lead matters
    for (; i < end; ++i) exponent = std::min(exponent * 10 + (s_[i] - '0'), 1000000000LL);
    return lead + (negative ? -exponent : exponent) < 0;
  }

  double number() {
    const size_t start = pos_;
    if (peek() == '-') ++pos_;
    if (peek() == '0') {
      ++pos_;
    } else if (peek() >= '1' && peek() <= '9') {
      while (peek() >= '0' && peek() <= '9') ++pos_;
    } else {
      error("expected a value");
    }
    if (peek() == '.') {
      ++pos_;
      if (!(peek() >= '0' && peek() <= '9')) error("expected a digit after '.'");
      while (peek() >= '0' && peek() <= '9') ++pos_;
    }
    if (peek() == 'e' || peek() == 'E') {
      ++pos_;
      if (peek() == '+' || peek() == '-') ++pos_;
      if (!(peek() >= '0' && peek() <= '9')) error("expected a digit in the exponent");
      while (peek() >= '0' && peek() <= '9') ++pos_;
    }
    double v = 0;
    const auto r = std::from_chars(s_.data() + start, s_.data() + pos_, v);
    // from_chars says "out of range" both for a magnitude above the largest double and for
    // one below the smallest subnormal (1e-330): the latter reads as the nearest double, a
    // zero of its sign, as other JSON readers read it; only the former is an error.
    if (r.ec == std::errc::result_out_of_range && below_one(start, pos_)) return s_[start] == '-' ? -0.0 : 0.0;
    if (r.ec == std::errc::result_out_of_range) {
      pos_ = start;
      error("number out of range");
    }
    if (r.ec != std::errc()) {
      pos_ = start;
      error("invalid number");
    }
    return v;
  }
};

void escape_to(std::string& out, const std::string& s) {
  out += '"';
  for (const char ch : s) {
    const unsigned char c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\n': out += "\\n"; break;
      case '\r': out += "\\r"; break;
      case '\t': out += "\\t"; break;
      case '\b': out += "\\b"; break;
      case '\f': out += "\\f"; break;
      default:
        if (c < 0x20) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04x", c);
          out += buf;
        } else {
          out += ch;
        }
    }
  }
  out += '"';
}

[[noreturn]] void type_error(const char* want, Value::Type got) {
  throw Error(std::string("JSON: expected ") + want + ", found " + Value::type_name(got));
}

}  // namespace

Value Value::parse(const std::string& text, const std::string& source, bool allow_nonfinite) {
  return Parser(text, source, allow_nonfinite).document();
}

bool find_nonfinite(const Value& v, std::string* where) {
  if (v.is_number()) {
    if (std::isfinite(v.as_number())) return false;
    where->clear();
    return true;
  }
  if (v.is_array())
    for (size_t i = 0; i < v.size(); ++i)
      if (find_nonfinite(v[i], where)) {
        *where = "[" + std::to_string(i) + "]" + *where;
        return true;
      }
  if (v.is_object())
    for (const Value::Member& m : v.members())
      if (find_nonfinite(m.second, where)) {
        *where = "." + m.first + *where;
        return true;
      }
  return false;
}

std::string in_source(const std::string& source, const std::exception& e) {
  const std::string m = e.what();
  if (m.compare(0, source.size(), source) == 0) return m;
  return source + ": " + (m.compare(0, 6, "JSON: ") == 0 ? m.substr(6) : m);
}

const char* Value::type_name(Type t) {
  switch (t) {
    case Type::Null: return "null";
    case Type::Bool: return "a boolean";
    case Type::Number: return "a number";
    case Type::String: return "a string";
    case Type::Array: return "an array";
    case Type::Object: return "an object";
  }
  return "?";
}

bool Value::as_bool() const {
  if (type_ != Type::Bool) type_error("a boolean", type_);
  return bool_;
}
double Value::as_number() const {
  if (type_ != Type::Number) type_error("a number", type_);
  return num_;
}
const std::string& Value::as_string() const {
  if (type_ != Type::String) type_error("a string", type_);
  return str_;
}

size_t Value::size() const {
  if (type_ == Type::Array) return arr_.size();
  if (type_ == Type::Object) return obj_.size();
  type_error("an array or an object", type_);
}
const Value& Value::operator[](size_t i) const {
  if (type_ != Type::Array) type_error("an array", type_);
  if (i >= arr_.size()) throw Error("JSON: index " + std::to_string(i) + " out of range (size " + std::to_string(arr_.size()) + ")");
  return arr_[i];
}
Value& Value::push_back(Value v) {
  if (type_ != Type::Array) type_error("an array", type_);
  arr_.push_back(std::move(v));
  return arr_.back();
}
const std::vector<Value>& Value::elements() const {
  if (type_ != Type::Array) type_error("an array", type_);
  return arr_;
}

const Value* Value::find(const std::string& key) const {
  if (type_ != Type::Object) type_error("an object", type_);
  for (const Member& m : obj_)
    if (m.first == key) return &m.second;
  return nullptr;
}
const Value& Value::at(const std::string& key) const {
  const Value* v = find(key);
  if (!v) throw Error("JSON: missing key \"" + key + "\"");
  return *v;
}
Value& Value::set(const std::string& key, Value v) {
  if (type_ != Type::Object) type_error("an object", type_);
  for (Member& m : obj_)
    if (m.first == key) {
      m.second = std::move(v);
      return m.second;
    }
  obj_.emplace_back(key, std::move(v));
  return obj_.back().second;
}
const std::vector<Value::Member>& Value::members() const {
  if (type_ != Type::Object) type_error("an object", type_);
  return obj_;
}

std::string Value::dump(int indent) const {
  std::string out;
  dump_to(out, indent, 0);
  return out;
}

void Value::dump_to(std::string& out, int indent, int level) const {
  auto newline = [&](int lv) {
    if (indent < 0) return;
    out += '\n';
    out.append(size_t(indent * lv), ' ');
  };
  switch (type_) {
    case Type::Null: out += "null"; break;
    case Type::Bool: out += bool_ ? "true" : "false"; break;
    case Type::Number: {
      if (!std::isfinite(num_)) {
        out += "null";
        break;
      }
      char buf[32];
      const auto r = std::to_chars(buf, buf + sizeof buf, num_);
      out.append(buf, r.ptr);
      break;
    }
    case Type::String: escape_to(out, str_); break;
    case Type::Array: {
      out += '[';
      // Arrays of numbers stay on one line: they are the bulk of our files.
      bool flat = true;
      for (const Value& v : arr_) flat = flat && (v.is_number() || v.is_null() || v.is_bool());
      for (size_t i = 0; i < arr_.size(); ++i) {
        if (i) out += ',';
        if (flat) {
          if (i && indent >= 0) out += ' ';
        } else {
          newline(level + 1);
        }
        arr_[i].dump_to(out, indent, level + 1);
      }
      if (!flat && !arr_.empty()) newline(level);
      out += ']';
      break;
    }
    case Type::Object: {
      out += '{';
      for (size_t i = 0; i < obj_.size(); ++i) {
        if (i) out += ',';
        newline(level + 1);
        escape_to(out, obj_[i].first);
        out += indent < 0 ? ":" : ": ";
        obj_[i].second.dump_to(out, indent, level + 1);
      }
      if (!obj_.empty()) newline(level);
      out += '}';
      break;
    }
  }
}

}  // namespace json
