// nn/io/json.h — the project's one JSON reader and writer (RFC 8259).
//
// Value is a tree of null / bool / number (double) / string / array / object;
// objects keep their keys in file order. parse() throws json::Error whose message
// names the source, line and column ("keypoints.json:3:17: expected ','"). Nesting
// is limited to 512 levels so hostile input cannot exhaust the stack. A key given twice
// in one object is an error (RFC 8259 leaves it open; a silent last-one-wins read a
// safetensors tensor named twice from the other's bytes).
#pragma once

#include <cstddef>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace json {

struct Error : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Value {
 public:
  enum class Type { Null, Bool, Number, String, Array, Object };
  using Member = std::pair<std::string, Value>;

  Value() = default;  // null
  Value(std::nullptr_t) {}
  Value(bool b) : type_(Type::Bool), bool_(b) {}
  Value(double x) : type_(Type::Number), num_(x) {}
  Value(int x) : type_(Type::Number), num_(x) {}
  Value(long x) : type_(Type::Number), num_(double(x)) {}
  Value(long long x) : type_(Type::Number), num_(double(x)) {}
  Value(unsigned x) : type_(Type::Number), num_(x) {}
  Value(unsigned long x) : type_(Type::Number), num_(double(x)) {}
  Value(unsigned long long x) : type_(Type::Number), num_(double(x)) {}
  Value(float x) : type_(Type::Number), num_(x) {}
  Value(const char* s) : type_(Type::String), str_(s) {}
  Value(std::string s) : type_(Type::String), str_(std::move(s)) {}
  static Value array() {
    Value v;
    v.type_ = Type::Array;
    return v;
  }
  static Value object() {
    Value v;
    v.type_ = Type::Object;
    return v;
  }
  template <typename It>
  static Value array(It first, It last) {
    Value v = array();
    for (; first != last; ++first) v.push_back(Value(*first));
    return v;
  }

  // source: a name for messages (a path, or "<string>"). allow_nonfinite accepts the
  // NaN, Infinity and -Infinity literals that Python's json module writes.
  static Value parse(const std::string& text, const std::string& source = "<string>", bool allow_nonfinite = false);

  Type type() const { return type_; }
  bool is_null() const { return type_ == Type::Null; }
  bool is_bool() const { return type_ == Type::Bool; }
  bool is_number() const { return type_ == Type::Number; }
  bool is_string() const { return type_ == Type::String; }
  bool is_array() const { return type_ == Type::Array; }
  bool is_object() const { return type_ == Type::Object; }
  static const char* type_name(Type t);

  // Typed access; throws json::Error naming the expected and actual type.
  bool as_bool() const;
  double as_number() const;
  const std::string& as_string() const;

  // Arrays.
  size_t size() const;  // elements of an array or members of an object
  const Value& operator[](size_t i) const;
  Value& push_back(Value v);
  const std::vector<Value>& elements() const;

  // Objects.
  const Value* find(const std::string& key) const;  // nullptr if absent
  const Value& at(const std::string& key) const;    // throws if absent
  Value& set(const std::string& key, Value v);      // replaces an existing key
  const std::vector<Member>& members() const;

  // indent < 0: one line; otherwise pretty-printed with that many spaces.
  // Numbers are written shortest-round-trip; NaN and infinities as null.
  std::string dump(int indent = -1) const;

 private:
  Type type_ = Type::Null;
  bool bool_ = false;
  double num_ = 0;
  std::string str_;
  std::vector<Value> arr_;
  std::vector<Member> obj_;
  void dump_to(std::string& out, int indent, int level) const;
};

// e's message naming source: a typed-access error ("JSON: missing key \"beta\"") does not
// know its document, so readers catch it and report "PATH: missing key \"beta\""; a parse
// error, which names source already, is returned as it is.
std::string in_source(const std::string& source, const std::exception& e);
// True when v holds a NaN or an infinite number; *where is then the first one's place, in
// jq's notation (".frames[3].pose[5]"; "" for v itself). Results are checked with it
// before they are written, since dump() would turn such a number into null without a word.
bool find_nonfinite(const Value& v, std::string* where);

}  // namespace json
