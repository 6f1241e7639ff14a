// Sub-commands of the `moddm` tool register themselves here, one file per command.
#pragma once
#include <atomic>
#include <functional>
#include <map>
#include <string>
#include <vector>

namespace moddm::cli {

struct Command {
  std::string summary;
  std::function<int(const std::vector<std::string>& args)> run;
};

std::map<std::string, Command>& commands();

struct RegisterCommand {
  RegisterCommand(const std::string& name, std::string summary, std::function<int(const std::vector<std::string>&)> run) {
    commands()[name] = Command{std::move(summary), std::move(run)};
  }
};

// While alive, the first Ctrl-C sets the flag (a trainer then checkpoints and returns) and a second one kills the
// process at once.
class InterruptFlag {
 public:
  InterruptFlag();
  ~InterruptFlag();
  InterruptFlag(const InterruptFlag&) = delete;
  InterruptFlag& operator=(const InterruptFlag&) = delete;
  const std::atomic<bool>* flag() const;
};

// Thrown by Args::allow_only when --help or -h was given: main prints the command's summary and these flags.
struct HelpRequested {
  std::vector<std::string> flags;
};

// Minimal flag parsing shared by all commands: positional arguments and --flag value / --switch.
class Args {
 public:
  Args(const std::vector<std::string>& args, const std::vector<std::string>& switches = {});
  const std::vector<std::string>& positional() const { return positional_; }
  bool has(const std::string& flag) const;
  std::string get(const std::string& flag, const std::string& fallback) const;
  std::string require(const std::string& flag) const;
  int get_int(const std::string& flag, int fallback) const;
  double get_double(const std::string& flag, double fallback) const;
  // Throws if any flag other than `known` was given, naming it; throws HelpRequested on --help / -h.
  void allow_only(const std::vector<std::string>& known) const;

 private:
  std::vector<std::string> positional_;
  std::map<std::string, std::string> flags_;
};

}  // namespace moddm::cli
