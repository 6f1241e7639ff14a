// Reading and writing NumPy .npy files (format 1.0-3.0, little-endian float32/float64, C order).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace moddm {

// An n-dimensional array of doubles in C order; .npy float32 and float64 both load into it.
struct NpyArray {
  std::vector<int64_t> shape;
  std::vector<double> data;

  int64_t size() const;
  int64_t dim(size_t i) const { return shape.at(i); }
};

enum class NpyDtype { Float32, Float64 };

// Throws std::runtime_error naming the file and what is wrong (dtype, byte order, Fortran order, truncation).
NpyArray read_npy(const std::string& path);
void write_npy(const std::string& path, const NpyArray& array, NpyDtype dtype = NpyDtype::Float32);
void write_npy(const std::string& path, const std::vector<int64_t>& shape, const float* data);

}  // namespace moddm
