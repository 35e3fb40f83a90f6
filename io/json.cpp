#include "io/json.h"

#include <fmt/format.h>

#include <cmath>

namespace mvis {

std::string JsonWriter::escape(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    switch (c) {
      case '"': o += "\\\""; break;
      case '\\': o += "\\\\"; break;
      case '\n': o += "\\n"; break;
      case '\t': o += "\\t"; break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) o += fmt::format("\\u{:04x}", static_cast<int>(c));
        else o += c;
    }
  }
  return o + "\"";
}

void JsonWriter::sep() {
  if (after_key_) {
    after_key_ = false;
    return;
  }
  if (!first_) out_ += ", ";
  first_ = false;
}

JsonWriter& JsonWriter::begin_object() {
  sep();
  out_ += "{";
  first_ = true;
  ++depth_;
  return *this;
}
JsonWriter& JsonWriter::end_object() {
  out_ += "}";
  first_ = false;
  --depth_;
  return *this;
}
JsonWriter& JsonWriter::begin_array() {
  sep();
  out_ += "[";
  first_ = true;
  return *this;
}
JsonWriter& JsonWriter::end_array() {
  out_ += "]";
  first_ = false;
  return *this;
}
JsonWriter& JsonWriter::key(const std::string& k) {
  sep();
  out_ += escape(k) + ": ";
  after_key_ = true;
  return *this;
}
JsonWriter& JsonWriter::value(const std::string& s) {
  sep();
  out_ += escape(s);
  return *this;
}
JsonWriter& JsonWriter::value(double d) {
  sep();
  out_ += std::isfinite(d) ? fmt::format("{}", d) : "null";
  return *this;
}
JsonWriter& JsonWriter::value(uint64_t v) {
  sep();
  out_ += std::to_string(v);
  return *this;
}
JsonWriter& JsonWriter::value(int64_t v) {
  sep();
  out_ += std::to_string(v);
  return *this;
}
JsonWriter& JsonWriter::value(bool b) {
  sep();
  out_ += b ? "true" : "false";
  return *this;
}

}  // namespace mvis
