<?xml version="1.0"?>
<opencv_storage>
<rvec>1.75 0.32 -0.41</rvec>
<tvec>-520.5 130.25 1650.0</tvec>
</opencv_storage>
