#include <cstdio>
#include <algorithm>
#include <csignal>
#include <exception>
#include <stdexcept>

#include "cli/command.h"
#include "motion/progress.h"

namespace moddm::cli {

std::map<std::string, Command>& commands() {
  static std::map<std::string, Command> registry;
  return registry;
}

namespace {
std::atomic<bool> g_interrupted{false};
void on_interrupt(int) {
  g_interrupted.store(true);
  std::signal(SIGINT, SIG_DFL);
}
}  // namespace

InterruptFlag::InterruptFlag() {
  g_interrupted.store(false);
  std::signal(SIGINT, on_interrupt);
}
InterruptFlag::~InterruptFlag() { std::signal(SIGINT, SIG_DFL); }
const std::atomic<bool>* InterruptFlag::flag() const { return &g_interrupted; }

Args::Args(const std::vector<std::string>& args, const std::vector<std::string>& switches) {
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string& a = args[i];
    if (a == "--help" || a == "-h") {
      flags_["help"] = "1";
    } else if (a.rfind("--", 0) == 0 && a.size() > 2) {
      std::string name = a.substr(2);
      size_t eq = name.find('=');
      if (eq != std::string::npos) {
        flags_[name.substr(0, eq)] = name.substr(eq + 1);
      } else if (std::find(switches.begin(), switches.end(), name) != switches.end()) {
        flags_[name] = "1";
      } else {
        if (i + 1 >= args.size()) throw std::invalid_argument("--" + name + " needs a value");
        flags_[name] = args[++i];
      }
    } else {
      positional_.push_back(a);
    }
  }
}

bool Args::has(const std::string& flag) const { return flags_.count(flag) > 0; }

std::string Args::get(const std::string& flag, const std::string& fallback) const {
  auto it = flags_.find(flag);
  return it == flags_.end() ? fallback : it->second;
}

std::string Args::require(const std::string& flag) const {
  auto it = flags_.find(flag);
  if (it == flags_.end()) throw std::invalid_argument("missing required flag --" + flag);
  return it->second;
}

int Args::get_int(const std::string& flag, int fallback) const {
  if (!has(flag)) return fallback;
  try {
    size_t used = 0;
    int v = std::stoi(get(flag, ""), &used);
    if (used != get(flag, "").size()) throw std::invalid_argument("");
    return v;
  } catch (const std::logic_error&) {
    throw std::invalid_argument("--" + flag + " expects a whole number, got '" + get(flag, "") + "'");
  }
}

double Args::get_double(const std::string& flag, double fallback) const {
  if (!has(flag)) return fallback;
  try {
    size_t used = 0;
    double v = std::stod(get(flag, ""), &used);
    if (used != get(flag, "").size()) throw std::invalid_argument("");
    return v;
  } catch (const std::logic_error&) {
    throw std::invalid_argument("--" + flag + " expects a number, got '" + get(flag, "") + "'");
  }
}

void Args::allow_only(const std::vector<std::string>& known) const {
  if (has("help")) throw HelpRequested{known};
  for (const auto& [name, value] : flags_)
    if (std::find(known.begin(), known.end(), name) == known.end())
      throw std::invalid_argument("unknown flag --" + name);
}

}  // namespace moddm::cli

namespace {
void usage() {
  std::fprintf(stderr, "usage: moddm <command> [args]\n\ncommands:\n");
  for (const auto& [name, command] : moddm::cli::commands())
    std::fprintf(stderr, "  %-18s %s\n", name.c_str(), command.summary.c_str());
}
}  // namespace

int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "-h" || args[0] == "--help") {
    usage();
    return args.empty() ? 2 : 0;
  }
  // Two-word commands ("train vq") are registered under their joined name.
  std::string name = args[0];
  size_t consumed = 1;
  if (args.size() > 1 && moddm::cli::commands().count(name + " " + args[1])) {
    name += " " + args[1];
    consumed = 2;
  }
  auto it = moddm::cli::commands().find(name);
  if (it == moddm::cli::commands().end()) {
    std::fprintf(stderr, "moddm: unknown command '%s'\n\n", name.c_str());
    usage();
    return 2;
  }
  try {
    return it->second.run(std::vector<std::string>(args.begin() + consumed, args.end()));
  } catch (const moddm::cli::HelpRequested& help) {
    std::string flags;
    for (const auto& flag : help.flags) flags += " --" + flag;
    std::fprintf(stderr, "usage: moddm %s\n  %s\n\nflags:%s\n", name.c_str(), it->second.summary.c_str(),
                 flags.c_str());
    return 0;
  } catch (const moddm::Cancelled& e) {
    std::fprintf(stderr, "moddm %s: %s\n", name.c_str(), e.what());
    return 130;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "moddm %s: error: %s\n", name.c_str(), e.what());
    return 1;
  }
}
