// 7-Scenes / 3DMatch frame-NNNNNN.pose.txt (4x4 camera-to-world), validated as a pose.
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string name = "fuzz/frame-000000.pose.txt";
  sffuzz::run_parser(name, [&] {
    auto m = parse_numbers_text(sffuzz::as_text(data, size), name, 16, "a 4x4 camera-to-world matrix");
    if (m.size() != 16) sffuzz::finding("pose parser returned a wrong count", std::to_string(m.size()));
    PoseResult p = pose_from_matrix(m.data());
    if (!p.bad && !std::isfinite(p.T.t.x + p.T.t.y + p.T.t.z)) sffuzz::finding("accepted a non-finite pose", name);
  });
  return 0;
}
