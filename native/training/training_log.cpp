#include "training/training_log.h"

#include <fstream>

#include "models/model_file.h"

namespace moddm {

void truncate_training_log(const std::string& path, int64_t step) {
  std::ifstream in(path);
  if (!in) return;
  std::string line, kept;
  while (std::getline(in, line)) {
    if (line.empty()) continue;
    if (line.rfind("step,", 0) == 0 || std::stoll(line.substr(0, line.find(','))) <= step) kept += line + "\n";
  }
  in.close();
  model_file::write_text_atomic(path, kept);
}

}  // namespace moddm
