// Parts of the Python module register their bindings here, one file per layer.
#pragma once
#include <pybind11/pybind11.h>

#include <functional>
#include <vector>

namespace moddm::python {

using Binder = std::function<void(pybind11::module_&)>;
std::vector<Binder>& binders();

struct RegisterBindings {
  explicit RegisterBindings(Binder binder) { binders().push_back(std::move(binder)); }
};

}  // namespace moddm::python
