// Item documents from the dataset and the assets stage's outputs.
#include <spdlog/spdlog.h>

#include "rar/assets.hpp"
#include "rar/dataset.hpp"
#include "rar/retrieval.hpp"

namespace rar {

ItemDocument item_document(const Item& item, const ManualPages* pages,
                           const PartsOverview* overview) {
  ItemDocument d;
  d.id = item.id();
  d.category = item.category;
  d.name = item.name;
  if (pages) {
    d.page_count = static_cast<int>(pages->pages.size());
    for (const ManualPage& p : pages->pages) d.page_texts.push_back(p.text);
    if (const ManualPage* cover = pages->cover()) d.cover_image = cover->image;
  } else {
    for (const auto& pdf : item.assets.manuals) {
      try {
        d.page_count += pdf_page_count(pdf);
      } catch (const std::exception& e) {
        spdlog::warn("item {}: {}", d.id, e.what());  // its other manuals still count
      }
    }
  }
  if (overview) d.overview_image = overview->image;
  return d;
}

}  // namespace rar
