/// @file error.h
/// @brief The typed exceptions of mvis. Library code throws; `main` alone turns
/// them into one line on stderr and an exit code (see README, "Exit codes").
#pragma once

#include <fmt/format.h>

#include <stdexcept>
#include <string>

namespace mvis {

/// "FILE: what", unless `what` begins with "FILE: " already (an error from
/// a lower layer that named the file itself): one name, not two.
inline std::string with_file(const std::string& file, const std::string& what) {
  if (what.size() > file.size() + 1 && what.compare(0, file.size(), file) == 0 && what.compare(file.size(), 2, ": ") == 0)
    return what;
  return file + ": " + what;
}

/// Exit codes documented in README.md.
enum class ExitCode : int { Ok = 0, Usage = 1, BadInput = 2, Io = 3, Internal = 4 };

class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
  virtual ExitCode code() const { return ExitCode::Internal; }
};

/// Wrong use of the command line or of an API argument.
class UsageError : public Error {
 public:
  using Error::Error;
  ExitCode code() const override { return ExitCode::Usage; }
};

/// The user's data is wrong: the message names the file and line or dataset.
class InputError : public Error {
 public:
  using Error::Error;
  ExitCode code() const override { return ExitCode::BadInput; }
};

/// The system failed us: missing file, unwritable output, full disk, memory.
class IoError : public Error {
 public:
  using Error::Error;
  ExitCode code() const override { return ExitCode::Io; }
};

/// A broken invariant inside mvis.
class InternalError : public Error {
 public:
  using Error::Error;
  ExitCode code() const override { return ExitCode::Internal; }
};

#define MVIS_CHECK(cond)                                                                  \
  do {                                                                                    \
    if (!(cond))                                                                          \
      throw ::mvis::InternalError(fmt::format("internal check failed: {} ({}:{})", #cond, \
                                              __FILE__, __LINE__));                       \
  } while (0)

}  // namespace mvis
