// A structural check of a weight archive (LibTorch's zip of pickles and tensor records) before LibTorch reads it.
// LibTorch trusts the sizes inside: a record's size in the zip directory, each string length and memo id in a
// pickle, and each storage's element count are allocated or read before anything checks them, so a damaged file
// can claim 4 GiB and get it, or have a tensor read past its record. This check reads only the zip directory, the
// pickles' opcodes (against a model of the unpickler's stack) and the TorchScript source, and refuses any size that
// the file cannot hold and any source line other than those LibTorch writes for named tensors (its parser crashes
// on some others).
#pragma once
#include <cstdint>
#include <string>

namespace moddm {

// Throws std::runtime_error saying what is wrong when `bytes` is not a zip whose records each fit in the file and
// in `max_record_bytes`, when a record is listed twice, when a pickle record (*.pkl) holds an unknown opcode, runs
// past its end, claims a string or byte array longer than what is left of it, stores memo ids out of order, pops
// what is not on its stack or refers to a tensor storage larger than its record, or when a source record
// (code/*.py) holds another line.
void check_weight_archive(const std::string& bytes, int64_t max_record_bytes);

// Throws std::runtime_error naming the line when TorchScript `source` (the record `name`) holds a line other than
// those LibTorch writes for an archive of named tensors.
void check_archive_source(const std::string& source, const std::string& name);

// The file's bytes, checked as above (the file is at most `max_record_bytes` plus the zip's overhead), for LibTorch
// to read from memory rather than from the file again.
std::string read_checked_weight_archive(const std::string& path, int64_t max_record_bytes);

}  // namespace moddm
