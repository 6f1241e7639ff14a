// --search N --lookahead L --passes P: how a command encodes motion into tokens (TokenSearch; --search 1 is nearest-code).
#pragma once
#include "cli/command.h"
#include "models/vqvae.h"

namespace moddm::cli {

// `flags` with the three above added, for Args::allow_only.
inline std::vector<std::string> with_token_search_flags(std::vector<std::string> flags) {
  flags.insert(flags.end(), {"search", "lookahead", "passes"});
  return flags;
}

inline TokenSearch token_search_flags(const Args& args, TokenSearch search = {}) {
  search.candidates = args.get_int("search", static_cast<int>(search.candidates));
  search.lookahead = args.get_int("lookahead", static_cast<int>(search.lookahead));
  search.passes = args.get_int("passes", static_cast<int>(search.passes));
  search.validate();
  return search;
}

}  // namespace moddm::cli
