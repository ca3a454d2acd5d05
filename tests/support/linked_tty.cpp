#include "linked_tty.hpp"

namespace magcal::testing {

LinkedTty::LinkedTty(std::string_view prefix) : dir_(prefix), link_(dir_.path() / "bridge") {
  plug();
}

void LinkedTty::unplug() {
  std::filesystem::remove(link_);
  pty_->close_master();
}

void LinkedTty::plug() {
  pty_ = std::make_unique<PtyPair>();
  std::filesystem::create_symlink(pty_->slave_path(), link_);
}

}  // namespace magcal::testing
