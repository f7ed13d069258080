#include "nn/io/toml.h"

#include <cctype>
#include <cstddef>
#include <string>

namespace nn {

namespace {

std::string trim(const std::string& s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

// A value's text as JSON: 'literal' strings double-quoted, `_` and a leading `+` dropped
// from numbers, everything after a `#` outside strings left out. depth: the open brackets
// at its end (more lines follow while it is above 0).
std::string value_as_json(const std::string& text, int* depth, const std::string& where) {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '#') break;
    if (c == '"' || c == '\'') {
      const size_t end = text.find(c, i + 1);
      if (end == std::string::npos) throw json::Error(where + ": unterminated string");
      const std::string body = text.substr(i + 1, end - i - 1);
      if (c == '\'' && body.find('"') != std::string::npos) throw json::Error(where + ": a literal string holding '\"' is not read");
      if (c == '"' && body.find('\\') != std::string::npos) throw json::Error(where + ": escapes in strings are not read");
      out += '"';
      for (char b : body) out += b == '\\' ? std::string("\\\\") : std::string(1, b);  // a literal string's backslashes are its own
      out += '"';
      i = end;
      continue;
    }
    if (c == '{') throw json::Error(where + ": inline tables are not read");
    if (c == '[') ++*depth;
    if (c == ']') --*depth;
    if (c == '_') continue;
    if (c == '+' && (out.empty() || out.back() == '[' || out.back() == ',' || std::isspace(static_cast<unsigned char>(out.back()))))
      continue;
    out += c;
  }
  return out;
}

// TOML allows a comma after an array's last element, JSON does not: each such comma dropped
// (outside strings). Python's toml package writes one in every array (Anipose's calibration.toml:
// size = [ 1920, 1080,]).
std::string drop_trailing_commas(const std::string& json) {
  std::string out;
  bool in_string = false;
  for (size_t i = 0; i < json.size(); ++i) {
    const char c = json[i];
    if (in_string) {
      out += c;
      if (c == '\\' && i + 1 < json.size()) out += json[++i];
      if (c == '"') in_string = false;
      continue;
    }
    if (c == '"') in_string = true;
    if (c == ']') {
      size_t k = out.size();
      while (k > 0 && std::isspace(static_cast<unsigned char>(out[k - 1]))) --k;
      if (k > 0 && out[k - 1] == ',') {
        size_t b = k - 1;  // the element before the comma ("[,]" stays wrong)
        while (b > 0 && std::isspace(static_cast<unsigned char>(out[b - 1]))) --b;
        if (b > 0 && out[b - 1] != '[' && out[b - 1] != ',') out.erase(k - 1, 1);
      }
    }
    out += c;
  }
  return out;
}

// A key or table name: bare, or one "quoted" string.
std::string name_of(const std::string& raw, const std::string& where) {
  const std::string k = trim(raw);
  if (k.size() >= 2 && (k.front() == '"' || k.front() == '\'') && k.back() == k.front()) return k.substr(1, k.size() - 2);
  if (k.empty()) throw json::Error(where + ": empty name");
  for (char c : k)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '_' && c != '-' && c != '.')
      throw json::Error(where + ": '" + k + "' is not a bare name (letters, digits, _, -, .)");
  return k;
}

}  // namespace

json::Value parse_toml(const std::string& text, const std::string& source) {
  json::Value root = json::Value::object();
  json::Value* table = &root;
  std::string key, value, key_where;
  int depth = 0, line_no = 0;
  size_t pos = 0;
  auto finish_value = [&] {
    if (table->find(key)) throw json::Error(key_where + ": \"" + key + "\" is given twice");
    try {
      table->set(key, json::Value::parse(drop_trailing_commas(value), key_where));
    } catch (const json::Error& e) {
      throw json::Error(key_where + ": the value of \"" + key + "\" is not read (" + e.what() + ")");
    }
  };
  while (pos <= text.size()) {
    const size_t nl = text.find('\n', pos);
    std::string line = text.substr(pos, nl == std::string::npos ? std::string::npos : nl - pos);
    pos = nl == std::string::npos ? text.size() + 1 : nl + 1;
    ++line_no;
    if (line_no == 1 && line.compare(0, 3, "\xEF\xBB\xBF") == 0) line.erase(0, 3);  // a UTF-8 byte order mark
    const std::string where = source + ":" + std::to_string(line_no);
    if (depth > 0) {  // an array going on
      value += " " + value_as_json(line, &depth, where);
      if (depth == 0) finish_value();
      continue;
    }
    const std::string t = trim(line);
    if (t.empty() || t[0] == '#') continue;
    if (t[0] == '[') {
      if (t.size() > 1 && t[1] == '[') throw json::Error(where + ": arrays of tables are not read");
      const size_t close = t.find(']');
      if (close == std::string::npos) throw json::Error(where + ": a table header without ']'");
      const std::string rest = trim(t.substr(close + 1));
      if (!rest.empty() && rest[0] != '#') throw json::Error(where + ": text after the table header");
      const std::string name = name_of(t.substr(1, close - 1), where);
      if (root.find(name)) throw json::Error(where + ": table [" + name + "] is given twice");
      table = &root.set(name, json::Value::object());  // the tables' keys go in it (root gains nothing else)
      continue;
    }
    const size_t eq = t.find('=');
    if (eq == std::string::npos) throw json::Error(where + ": expected 'key = value' or '[table]'");
    key = name_of(t.substr(0, eq), where);
    key_where = where;
    value = value_as_json(t.substr(eq + 1), &depth, where);
    if (depth < 0) throw json::Error(where + ": ']' without '['");
    if (depth == 0) finish_value();
  }
  if (depth > 0) throw json::Error(key_where + ": the array of \"" + key + "\" is not closed");
  return root;
}

}  // namespace nn
