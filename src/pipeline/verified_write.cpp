// See verified_write.hpp.
#include "pipeline/verified_write.hpp"

#include <future>
#include <string>

#include "scanforge/error.hpp"

namespace scanforge::pipeline_detail {

void write_verified_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format) {
  // The bytes are written on a helper thread, which commits only once the check (on this
  // thread, whose malloc arena holds the memory the extraction just freed) has passed.
  std::promise<MeshCheckReport> checked;
  std::future<MeshCheckReport> check = checked.get_future();
  std::future<void> written = std::async(std::launch::async, [&] {
    write_mesh(path, mesh, format, [&] {
      const MeshCheckReport chk = check.get();
      if (chk.printable) return;
      std::string why;
      for (const auto& p : chk.problems) why += (why.empty() ? "" : "; ") + p;
      throw Error(ErrorKind::internal, path.string() + ": not written: the extracted mesh failed its final check (" +
                                           why + "); please report this as a bug with the input");
    });
  });
  try {
    checked.set_value(check_mesh(mesh));
  } catch (...) {
    checked.set_exception(std::current_exception());
  }
  written.get();  // the write's own error, or the check's
}

}  // namespace scanforge::pipeline_detail
