// --world-size N --rank R --master HOST:PORT --dist-timeout S --backend gloo: the ranks of a data-parallel
// training run (docs/DISTRIBUTED.md). Without them the launcher variables WORLD_SIZE, RANK, MASTER_ADDR and
// MASTER_PORT (torchrun, Slurm scripts) apply; the flags win over the variables.
#pragma once
#include <stdexcept>
#include <string>
#include <vector>

#include "cli/command.h"
#include "training/distributed.h"

namespace moddm::cli {

// `flags` with the ones above added, for Args::allow_only.
inline std::vector<std::string> with_distributed_flags(std::vector<std::string> flags) {
  flags.insert(flags.end(), {"world-size", "rank", "master", "dist-timeout", "backend"});
  return flags;
}

inline DistributedOptions distributed_flags(const Args& args) {
  DistributedOptions o = DistributedOptions::from_environment();
  o.world_size = args.get_int("world-size", o.world_size);
  o.rank = args.get_int("rank", o.rank);
  if (args.has("master")) {
    const std::string master = args.get("master", "");
    const size_t colon = master.rfind(':');
    if (colon == std::string::npos || colon == 0 || colon + 1 == master.size())
      throw std::invalid_argument("--master " + master + ": expected HOST:PORT, e.g. --master 127.0.0.1:29500");
    o.master_addr = master.substr(0, colon);
    try {
      size_t used = 0;
      o.master_port = std::stoi(master.substr(colon + 1), &used);
      if (used != master.size() - colon - 1) throw std::invalid_argument("trailing characters");
    } catch (const std::exception&) {
      throw std::invalid_argument("--master " + master + ": the port must be a number, e.g. --master 127.0.0.1:29500");
    }
  }
  o.timeout_s = args.get_double("dist-timeout", o.timeout_s);
  o.backend = args.get("backend", o.backend);
  o.validate();
  return o;
}

// "" for one process, "  (rank R of N ...)" otherwise: the first line each rank prints.
inline std::string rank_note(const DistributedOptions& o) {
  return o.world_size == 1 ? std::string() : "  (" + o.describe() + ")";
}

}  // namespace moddm::cli
