#include "motion/npy.h"

#include <algorithm>
#include <cstring>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace moddm {
namespace {

[[noreturn]] void fail(const std::string& path, const std::string& what) {
  throw std::runtime_error(path + ": " + what);
}

// Value of `key` in the header dict, e.g. 'descr': '<f4' -> <f4.
std::string header_value(const std::string& header, const std::string& key, const std::string& path) {
  const std::string quoted = "'" + key + "'";
  size_t pos = header.find(quoted);
  if (pos == std::string::npos) fail(path, "the .npy header has no '" + key + "' entry");
  pos = header.find(':', pos);
  if (pos == std::string::npos) fail(path, "the .npy header is malformed near '" + key + "'");
  ++pos;
  while (pos < header.size() && header[pos] == ' ') ++pos;
  if (pos >= header.size()) fail(path, "the .npy header ends after '" + key + "'");
  char open = header[pos];
  char close = open == '(' ? ')' : open == '\'' ? '\'' : ',';
  size_t end = header.find(close, pos + 1);
  if (end == std::string::npos) fail(path, "the .npy header is malformed near '" + key + "'");
  if (open == '(' || open == '\'') return header.substr(pos + 1, end - pos - 1);
  return header.substr(pos, end - pos);
}

std::string make_header(const std::vector<int64_t>& shape, const char* descr) {
  std::ostringstream dict;
  dict << "{'descr': '" << descr << "', 'fortran_order': False, 'shape': (";
  for (size_t i = 0; i < shape.size(); ++i) dict << shape[i] << (shape.size() == 1 || i + 1 < shape.size() ? "," : "");
  dict << "), }";
  std::string header = dict.str();
  const size_t preamble = 10;  // magic(6) + version(2) + header length(2)
  size_t total = preamble + header.size() + 1;
  header.append((64 - total % 64) % 64, ' ');
  header.push_back('\n');
  return header;
}

void write_raw(const std::string& path, const std::vector<int64_t>& shape, const char* descr, const void* bytes,
               size_t nbytes) {
  std::ofstream out(path, std::ios::binary);
  if (!out) fail(path, "cannot open for writing");
  std::string header = make_header(shape, descr);
  const char magic[] = "\x93NUMPY\x01\x00";
  out.write(magic, 8);
  uint16_t len = static_cast<uint16_t>(header.size());
  char len_bytes[2] = {static_cast<char>(len & 0xff), static_cast<char>(len >> 8)};
  out.write(len_bytes, 2);
  out.write(header.data(), static_cast<std::streamsize>(header.size()));
  out.write(static_cast<const char*>(bytes), static_cast<std::streamsize>(nbytes));
  if (!out) fail(path, "write failed (disk full?)");
}

// A shape with a zero dimension holds nothing, however large its other dimensions (fuzz_npy: (1, 1e17, 2e10, 0)
// overflowed the plain product).
int64_t element_count(const std::vector<int64_t>& shape) {
  if (std::find(shape.begin(), shape.end(), 0) != shape.end()) return 0;
  int64_t n = 1;
  for (int64_t d : shape)
    if (d < 0 || __builtin_mul_overflow(n, d, &n))
      throw std::invalid_argument("an array shape whose element count does not fit in 64 bits");
  return n;
}

}  // namespace

int64_t NpyArray::size() const { return element_count(shape); }

NpyArray read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) fail(path, "cannot open (does the file exist?)");
  char magic[8];
  if (!in.read(magic, 8) || std::memcmp(magic, "\x93NUMPY", 6) != 0) fail(path, "not a .npy file (bad magic)");
  const int major = static_cast<unsigned char>(magic[6]);
  uint32_t header_len = 0;
  if (major == 1) {
    unsigned char b[2];
    if (!in.read(reinterpret_cast<char*>(b), 2)) fail(path, "truncated .npy header");
    header_len = b[0] | (b[1] << 8);
  } else if (major == 2 || major == 3) {
    unsigned char b[4];
    if (!in.read(reinterpret_cast<char*>(b), 4)) fail(path, "truncated .npy header");
    header_len = b[0] | (b[1] << 8) | (b[2] << 16) | (static_cast<uint32_t>(b[3]) << 24);
  } else {
    fail(path, "unsupported .npy format version " + std::to_string(major));
  }
  if (header_len > (1u << 20)) fail(path, "implausible .npy header length");
  std::string header(header_len, '\0');
  if (!in.read(header.data(), header_len)) fail(path, "truncated .npy header");

  const std::string descr = header_value(header, "descr", path);
  const std::string fortran = header_value(header, "fortran_order", path);
  if (fortran.find("True") != std::string::npos) fail(path, "Fortran-order arrays are not supported; save with C order");
  size_t item = 0;
  if (descr == "<f4" || descr == "=f4") item = 4;
  else if (descr == "<f8" || descr == "=f8") item = 8;
  else fail(path, "unsupported dtype '" + descr + "'; expected little-endian float32 (<f4) or float64 (<f8)");

  NpyArray array;
  std::stringstream dims(header_value(header, "shape", path));
  std::string token;
  while (std::getline(dims, token, ',')) {
    size_t first = token.find_first_not_of(' ');
    if (first == std::string::npos) continue;
    try {
      long long d = std::stoll(token.substr(first));
      if (d < 0) fail(path, "negative dimension in shape");
      array.shape.push_back(d);
    } catch (const std::logic_error&) {
      fail(path, "malformed shape in .npy header");
    }
  }
  in.seekg(0, std::ios::end);
  const int64_t available = static_cast<int64_t>(in.tellg()) - static_cast<int64_t>(10 + (major == 1 ? 0 : 2) + header_len);
  // The shape's product, checked against what the file holds as it grows: a forged shape must not overflow it.
  const int64_t capacity = std::max<int64_t>(available, 0) / static_cast<int64_t>(item);
  const bool empty = std::find(array.shape.begin(), array.shape.end(), 0) != array.shape.end();
  int64_t count = empty ? 0 : 1;
  for (int64_t d : array.shape) {
    if (empty) break;
    if (count > capacity / d) fail(path, "truncated data: the header's shape promises more values than the file holds");
    count *= d;
  }
  in.seekg(10 + (major == 1 ? 0 : 2) + header_len);
  array.data.resize(static_cast<size_t>(count));
  if (item == 8) {
    in.read(reinterpret_cast<char*>(array.data.data()), count * 8);
  } else {
    std::vector<float> values(static_cast<size_t>(count));
    in.read(reinterpret_cast<char*>(values.data()), count * 4);
    for (int64_t i = 0; i < count; ++i) array.data[i] = values[i];
  }
  if (!in) fail(path, "read failed");
  return array;
}

void write_npy(const std::string& path, const NpyArray& array, NpyDtype dtype) {
  if (array.size() != static_cast<int64_t>(array.data.size()))
    throw std::invalid_argument(path + ": array shape does not match its data size");
  if (dtype == NpyDtype::Float64) {
    write_raw(path, array.shape, "<f8", array.data.data(), array.data.size() * 8);
  } else {
    std::vector<float> values(array.data.begin(), array.data.end());
    write_raw(path, array.shape, "<f4", values.data(), values.size() * 4);
  }
}

void write_npy(const std::string& path, const std::vector<int64_t>& shape, const float* data) {
  write_raw(path, shape, "<f4", data, static_cast<size_t>(element_count(shape)) * 4);
}

}  // namespace moddm
