#include "python/module.h"

namespace moddm::python {
std::vector<Binder>& binders() {
  static std::vector<Binder> registry;
  return registry;
}
}  // namespace moddm::python

PYBIND11_MODULE(_moddm, m) {
  m.doc() = "moddm: text-to-motion with a discrete diffusion model (native core)";
  m.attr("__version__") = "0.1.0";
  for (auto& bind : moddm::python::binders()) bind(m);
}
