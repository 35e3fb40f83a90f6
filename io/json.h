/// @file json.h
/// @brief A minimal JSON writer for `--json` outputs (objects, arrays,
/// numbers, strings); keys keep insertion order.
#pragma once

#include <string>

namespace mvis {

class JsonWriter {
 public:
  JsonWriter& begin_object();
  JsonWriter& end_object();
  JsonWriter& begin_array();
  JsonWriter& end_array();
  JsonWriter& key(const std::string& k);
  JsonWriter& value(const std::string& s);
  JsonWriter& value(const char* s) { return value(std::string(s)); }
  JsonWriter& value(double d);
  JsonWriter& value(uint64_t v);
  JsonWriter& value(int64_t v);
  JsonWriter& value(int v) { return value(static_cast<int64_t>(v)); }
  JsonWriter& value(bool b);
  const std::string& str() const { return out_; }
  static std::string escape(const std::string& s);

 private:
  void sep();
  std::string out_;
  bool first_ = true;
  bool after_key_ = false;
  int depth_ = 0;
};

}  // namespace mvis
