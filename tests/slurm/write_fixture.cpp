// slurm-fixture-data OUT: writes the fixture dataset (tests/fixture_dataset.hpp: 6 items in 2
// categories, meshes and manuals made by code) to OUT, for the Slurm test's runs, and prints
// its item ids (comma-joined, dataset order).
#include <filesystem>
#include <iostream>

#include "fixture_dataset.hpp"

int main(int argc, char** argv) {
  if (argc != 2) {
    std::cerr << "usage: slurm-fixture-data OUT\n";
    return 2;
  }
  const std::filesystem::path out = argv[1];
  if (std::filesystem::exists(out)) {
    std::cerr << "slurm-fixture-data: " << out.string() << " exists\n";
    return 2;
  }
  rar::test::FixtureDataset fixture;
  std::filesystem::create_directories(out.parent_path());
  std::filesystem::copy(fixture.root(), out, std::filesystem::copy_options::recursive);
  std::cout << rar::test::FixtureDataset::ids() << "\n";
  return 0;
}
