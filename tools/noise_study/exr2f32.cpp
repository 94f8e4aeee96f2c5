// exr2f32: convert single-channel OpenEXR depth maps (Record3D export, channel "R",
// HALF or FLOAT, metres) to one raw little-endian file the Python study can mmap.
// Output layout: int32 n, int32 width, int32 height, then n*height*width float32
// (row-major, NaN kept as NaN). Build (measure.py does this automatically):
//   g++ -O2 -std=c++20 exr2f32.cpp -o exr2f32 $(pkg-config --cflags --libs OpenEXR)
// Usage: exr2f32 OUT.bin IN0.exr IN1.exr ...
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfInputFile.h>
#include <ImathBox.h>
#include <cstdint>
#include <cstdio>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 3) { std::fprintf(stderr, "usage: %s OUT.bin IN.exr...\n", argv[0]); return 2; }
  std::FILE* out = std::fopen(argv[1], "wb");
  if (!out) { std::perror(argv[1]); return 1; }
  int32_t n = argc - 2, w0 = -1, h0 = -1;
  std::fwrite(&n, 4, 1, out); std::fwrite(&w0, 4, 1, out); std::fwrite(&h0, 4, 1, out);
  std::vector<float> buf;
  for (int i = 2; i < argc; ++i) {
    try {
      Imf::InputFile f(argv[i]);
      Imath::Box2i dw = f.header().dataWindow();
      int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
      if (w0 < 0) { w0 = w; h0 = h; }
      if (w != w0 || h != h0) { std::fprintf(stderr, "%s: size mismatch\n", argv[i]); return 1; }
      const char* ch = f.header().channels().findChannel("R") ? "R" : f.header().channels().begin().name();
      buf.assign(size_t(w) * h, 0.f);
      Imf::FrameBuffer fb;
      fb.insert(ch, Imf::Slice(Imf::FLOAT, (char*)(buf.data() - dw.min.x - size_t(dw.min.y) * w),
                               sizeof(float), sizeof(float) * w));
      f.setFrameBuffer(fb);
      f.readPixels(dw.min.y, dw.max.y);
      std::fwrite(buf.data(), sizeof(float), buf.size(), out);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "%s: %s\n", argv[i], e.what()); return 1;
    }
  }
  std::fseek(out, 4, SEEK_SET); std::fwrite(&w0, 4, 1, out); std::fwrite(&h0, 4, 1, out);
  std::fclose(out);
  return 0;
}
