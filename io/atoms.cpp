#include "io/atoms.h"

namespace mvis {

void AtomBatch::clear() {
  position.clear();
  species.clear();
  id.clear();
  for (auto& s : scalars) s.clear();
}

void AtomBatch::reserve(size_t n) {
  position.reserve(3 * n);
  species.reserve(n);
  id.reserve(n);
  for (auto& s : scalars) s.reserve(n);
}

}  // namespace mvis
