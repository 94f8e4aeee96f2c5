// Sector / band arithmetic (including the wrap-around) and the finish gate's messages.
#include <gtest/gtest.h>

#include <cmath>

#include "scanforge/session.hpp"

namespace {
using namespace scanforge;
constexpr double kPi = 3.14159265358979323846;
double rad(double deg) { return deg * kPi / 180; }

TEST(Sectors, CentredOnTheOrigin) {
  // 12 sectors of 30 degrees, sector 0 spans origin -15 .. +15.
  EXPECT_EQ(sector_of_bearing(rad(0), 0, 12), 0);
  EXPECT_EQ(sector_of_bearing(rad(14.9), 0, 12), 0);
  EXPECT_EQ(sector_of_bearing(rad(15.1), 0, 12), 1);
  EXPECT_EQ(sector_of_bearing(rad(-14.9), 0, 12), 0);
  EXPECT_EQ(sector_of_bearing(rad(-15.1), 0, 12), 11);
  EXPECT_EQ(sector_of_bearing(rad(180), 0, 12), 6);
  EXPECT_EQ(sector_of_bearing(rad(344.9), 0, 12), 11);
  EXPECT_EQ(sector_of_bearing(rad(345.1), 0, 12), 0);
}

TEST(Sectors, WrapAroundPlusMinusPi) {
  // atan2 bearings jump from +pi to -pi; the origin near the jump must not split a sector.
  const double origin = rad(179);
  EXPECT_EQ(sector_of_bearing(rad(179), origin, 12), 0);
  EXPECT_EQ(sector_of_bearing(rad(-179), origin, 12), 0);  // = 181 deg, 2 deg from the origin
  EXPECT_EQ(sector_of_bearing(rad(-166.5), origin, 12), 0); // = 193.5, sector 0 ends at 194
  EXPECT_EQ(sector_of_bearing(rad(-165), origin, 12), 1);   // = 195 deg, past the 194 deg boundary
  EXPECT_EQ(sector_of_bearing(rad(163), origin, 12), 11);   // 16 deg before the origin
  // Whole turns do not matter; any finite input is reduced.
  for (int k = -3; k <= 3; ++k)
    for (double b = -400; b <= 400; b += 7.3)
      EXPECT_EQ(sector_of_bearing(rad(b + 360.0 * k), rad(33), 12), sector_of_bearing(rad(b), rad(33), 12));
  // Every sector index is reachable and in range for odd counts too.
  for (int n : {1, 5, 7, 12, 36}) {
    std::vector<int> hit(std::size_t(n), 0);
    for (int d = 0; d < 3600; ++d) {
      int s = sector_of_bearing(rad(d * 0.1), rad(-77), n);
      ASSERT_GE(s, 0);
      ASSERT_LT(s, n);
      hit[std::size_t(s)]++;
    }
    for (int h : hit) EXPECT_GT(h, 0);
  }
}

TEST(Bands, Edges) {
  const std::vector<double> e{20, 50};
  EXPECT_EQ(band_of_elevation(-10, e), 0);
  EXPECT_EQ(band_of_elevation(19.99, e), 0);
  EXPECT_EQ(band_of_elevation(20, e), 1);
  EXPECT_EQ(band_of_elevation(49.9, e), 1);
  EXPECT_EQ(band_of_elevation(50, e), 2);
  EXPECT_EQ(band_of_elevation(89, e), 2);
  EXPECT_EQ(band_name(0, e), "below 20 deg");
  EXPECT_EQ(band_name(1, e), "20-50 deg");
  EXPECT_EQ(band_name(2, e), "above 50 deg");
}

TEST(Sectors, RunFormatting) {
  EXPECT_EQ(format_sector_runs({7}), "7");
  EXPECT_EQ(format_sector_runs({7, 8, 9}), "7-9");
  EXPECT_EQ(format_sector_runs({2, 5, 6, 7, 11, 12}), "2, 5-7, 11-12");
  EXPECT_EQ(format_sector_runs({}), "");
}

Coverage make_cov(std::vector<int> sectors) {
  Coverage c;
  c.sectors = int(sectors.size());
  c.sector_frames = std::move(sectors);
  c.band_edges_deg = {20, 50};
  c.band_frames = {0, 0, 0};
  return c;
}

TEST(Gate, MessagesSayExactlyWhatIsMissing) {
  GateOptions o;  // 60 frames, 1 per sector
  Coverage c = make_cov({5, 5, 5, 5, 5, 5, 0, 0, 0, 3, 4, 4});
  c.band_frames = {0, 41, 0};
  GateStatus g = evaluate_gate(c, 41, o);
  EXPECT_FALSE(g.open);
  EXPECT_EQ(g.message, "sectors 7-9 of 12 not yet seen; 41 of 60 frames");
  EXPECT_EQ(g.missing_sectors, (std::vector<int>{7, 8, 9}));

  c = make_cov({5, 5, 5, 5, 5, 5, 5, 0, 5, 5, 5, 5});
  c.band_frames = {0, 70, 0};
  g = evaluate_gate(c, 70, o);
  EXPECT_EQ(g.message, "sector 8 of 12 not yet seen; 70 of 60 frames");

  c = make_cov({5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5, 5});
  c.band_frames = {0, 59, 0};
  g = evaluate_gate(c, 59, o);
  EXPECT_FALSE(g.open);
  EXPECT_EQ(g.message, "all 12 sectors seen; 59 of 60 frames");

  g = evaluate_gate(c, 60, o);
  EXPECT_TRUE(g.open);
  EXPECT_EQ(g.message, "");
  EXPECT_EQ(g.note, "seen from one height only (20-50 deg): the top or undersides may be incomplete");

  c.band_frames = {10, 50, 0};
  g = evaluate_gate(c, 60, o);
  EXPECT_TRUE(g.open);
  EXPECT_EQ(g.note, "");

  // Requiring two bands closes the gate for a one-height scan and says so.
  o.min_bands = 2;
  c.band_frames = {0, 60, 0};
  g = evaluate_gate(c, 60, o);
  EXPECT_FALSE(g.open);
  EXPECT_EQ(g.message, "all 12 sectors seen; 60 of 60 frames; 1 of 2 elevation bands seen (20-50 deg)");

  // Several frames per sector.
  o = {};
  o.min_frames_per_sector = 3;
  c = make_cov({3, 3, 2, 3});
  g = evaluate_gate(c, 80, o);
  EXPECT_EQ(g.message, "sector 3 of 4 not yet seen (by 3 frames each); 80 of 60 frames");
  EXPECT_EQ(c.missing_sectors(3), (std::vector<int>{3}));
  EXPECT_TRUE(c.missing_sectors(1).empty());
}

TEST(Gate, ConfigurableThresholds) {
  GateOptions o;
  o.min_frames = 10;
  Coverage c = make_cov({1, 1, 1, 1, 1, 1});
  EXPECT_TRUE(evaluate_gate(c, 10, o).open);
  EXPECT_FALSE(evaluate_gate(c, 9, o).open);
  o.min_frames = 0;
  c = make_cov({1, 0, 1});
  EXPECT_EQ(evaluate_gate(c, 2, o).message, "sector 2 of 3 not yet seen; 2 of 0 frames");
}

}  // namespace
