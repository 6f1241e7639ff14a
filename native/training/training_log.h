// The CSV logs of the trainers.
#pragma once
#include <cstdint>
#include <string>

namespace moddm {

// Keeps the header and the rows up to `step`, so that a resumed run continues the log without duplicates.
void truncate_training_log(const std::string& path, int64_t step);

}  // namespace moddm
